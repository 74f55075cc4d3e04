# Set-up and entry points. `make demo` and `make test` work on a fresh clone:
# they create .venv and install exactly the environment of requirements.lock
# (every package pinned, torch the CPU build), then run.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
LOCK := requirements.lock
# The lock's compiler, pinned itself (make lock).
PIP_TOOLS := pip-tools==7.7.0
# The lock's installer (pinned; not in the lock: a tool, like pip-tools). uv does not read
# pip's configuration: pip's find-links (where the CPU torch wheel lies) is passed on.
UV := uv==0.13.15
UVX := $(VENV)/.tools/bin/uv
PIP_FIND_LINKS ?= $(shell $(PYTHON) -m pip config get global.find-links 2>/dev/null)
UV_LINKS := $(foreach d,$(PIP_FIND_LINKS),--find-links $(d)) $(if $(PIP_EXTRA_INDEX_URL),--extra-index-url $(PIP_EXTRA_INDEX_URL))
# Where pip finds the CPU torch wheel on a machine without it on disk: set
# PIP_EXTRA_INDEX_URL to PyTorch's CPU wheel index before `make`.

.PHONY: install-check print-uv-links venv lock test-latest system-deps demo test test-fast lint format bench bench-sim bench-render ci-render claims clean docs

$(STAMP): pyproject.toml $(LOCK)
	rm -rf $(VENV)
	# No pip in the venv to begin with (ensurepip took 7 of the set-up's 22 s here): uv,
	# fetched by the system's pip, installs the lock's exact pins, pip's own included, and
	# the package (8 s in all). Where uv cannot be had (no system pip, no uv wheel),
	# ensurepip and pip do the same.
	# (uv goes to $(VENV)/.tools, outside site-packages: the environment stays the lock's.)
	$(PYTHON) -m venv --without-pip $(VENV)
	if $(PYTHON) -m pip install --quiet --target $(VENV)/.tools $(UV) >/dev/null 2>&1 && \
	  $(UVX) pip install --quiet --python $(PY) --no-deps $(UV_LINKS) -r $(LOCK); then \
	  $(UVX) pip install --quiet --python $(PY) --no-deps --no-build-isolation -e . && \
	  $(UVX) pip check --quiet --python $(PY); \
	else \
	  $(PY) -m ensurepip --upgrade >/dev/null && \
	  $(PY) -m pip install --quiet --no-deps -r $(LOCK) && \
	  $(PY) -m pip install --quiet --no-deps --no-build-isolation -e . && \
	  $(PY) -m pip check; \
	fi
	touch $(STAMP)

venv: $(STAMP)

# uv's find-links and index options (pip's configuration passed on), for .ci/install-check.
print-uv-links:
	@echo $(UV_LINKS)

# The wheel and the sdist as a user gets them, in a clean venv with the example plug-in,
# run from a folder outside the clone (.ci/install-check).
install-check: venv system-deps
	.ci/install-check

# Regenerate the lock from pyproject.toml's ranges, requirements.in and constraints.txt:
# the newest releases they allow today, each pinned with ==.
lock:
	rm -rf .venv-lock
	$(PYTHON) -m venv .venv-lock
	.venv-lock/bin/pip install --quiet $(PIP_TOOLS)
	CUSTOM_COMPILE_COMMAND="make lock" .venv-lock/bin/pip-compile --quiet --upgrade --extra dev --strip-extras --allow-unsafe \
	  --no-emit-find-links --no-emit-index-url \
	  -o $(LOCK) pyproject.toml requirements.in
	rm -rf .venv-lock

# The early warning for the next release: the newest versions the ranges allow (torch
# kept at the CPU pin), in their own venv, and the whole test suite. Not part of .ci/run.
test-latest: system-deps
	rm -rf .venv-latest
	$(PYTHON) -m venv .venv-latest
	.venv-latest/bin/pip install --quiet --upgrade pip
	.venv-latest/bin/pip install --quiet --upgrade --upgrade-strategy eager -c constraints.txt -e '.[dev]'
	mkdir -p results
	.venv-latest/bin/pip freeze --exclude-editable | tr 'A-Z_' 'a-z-' | sort > results/latest-freeze.txt
	grep -E '^[a-z0-9]' $(LOCK) | tr 'A-Z_' 'a-z-' | sort > results/lock-pins.txt
	@echo "releases newer than the lock:"; comm -13 results/lock-pins.txt results/latest-freeze.txt || true
	.venv-latest/bin/python -m pytest -q

# Off-screen GL for the videos and their tests: EGL (Mesa) and OSMesa. Installed with
# apt-get when missing and we are root (CI); otherwise say what to install.
GL_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6
system-deps:
	@if ldconfig -p | grep -q 'libEGL.so.1 ' && ldconfig -p | grep -q 'libOSMesa.so'; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  echo "installing $(GL_PACKAGES)"; \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -q $(GL_PACKAGES) >/dev/null 2>&1 || \
	  { apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q $(GL_PACKAGES) >/dev/null; }; \
	else echo "missing GL libraries: sudo apt-get install $(GL_PACKAGES)"; exit 1; fi

demo: venv system-deps
	$(VENV)/bin/vaisdc-mj report --out results/report

test: venv system-deps lint
	$(PY) -m pytest -q

test-fast: venv
	$(PY) -m pytest -q -m "not slow"

lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: venv
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

bench: venv
	$(VENV)/bin/vaisdc-mj bench mpc --out results/bench/mpc.json

bench-sim: venv
	$(VENV)/bin/vaisdc-mj bench sim --out results/bench/sim.json

# The docs' marked figures from today's code: the main job, the studies behind the
# findings' other tables (the gap over N on both scenarios, the transfer over five
# plants, the linearisation, the model orders, the envelopes; about 4 min) and the mpc, sim and eval
# benches (about 15 min in all), their JSON taken into docs/data, every block rewritten
# (tests/studies/test_docgen.py holds them).
FILTERS := lqr,lqg,lqg-encoder,mpc-kf
SENSOR_MODELS := $(basename $(notdir $(wildcard examples/sensor_models/*.toml)))
GAP_N := --close --controllers lqr,mpc --segments 1,5,10,20 --base clamped --tissue axial
DOC_STUDIES := runout linear transfer linearize id-axial id-fixed env-paper env-mujoco sensing \
	cmp-paper cmp-noisy cmp-mujoco $(foreach m,$(SENSOR_MODELS),sm-$(m)) \
	$(foreach s,linear runout,$(foreach o,4 5 8,order-$(s)-$(o)))
docs: venv system-deps
	$(VENV)/bin/vaisdc-mj report --out results/report
	rm -rf results/docs-gap  # (fresh: a gap study resumes by config)
	$(VENV)/bin/vaisdc-mj gap $(GAP_N) --scenario runout --out results/docs-gap/runout
	$(VENV)/bin/vaisdc-mj gap $(GAP_N) --scenario linear --out results/docs-gap/linear
	$(VENV)/bin/vaisdc-mj bench mpc --out results/bench/mpc.json
	$(VENV)/bin/vaisdc-mj bench sim --out results/bench/sim.json
	$(VENV)/bin/vaisdc-mj bench eval --out results/bench/eval.json
	$(VENV)/bin/vaisdc-mj gap --close --transfer --controllers lqr --segments 10 \
		--base clamped,free --tissue axial,fixed --out results/docs-gap/transfer
	$(VENV)/bin/vaisdc-mj linearize --segments 10 --base clamped --forces 1,2,3,4 \
		--out results/docs-gap/linearize
	$(VENV)/bin/vaisdc-mj identify --segments 10 --order auto --out results/docs-gap/id-axial
	$(VENV)/bin/vaisdc-mj identify --segments 10 --tissue fixed --order auto \
		--out results/docs-gap/id-fixed
	for s in linear runout; do for o in 4 5 8; do $(VENV)/bin/vaisdc-mj gap --close \
		--scenario $$s --controllers lqr --segments 10 --tissue fixed,axial --order $$o \
		--out results/docs-gap/order-$$s-$$o || exit 1; done; done
	$(VENV)/bin/vaisdc-mj linearize --segments 10 --forces 0.25,6 --grid 41 --save-model \
		--out results/docs-gap/lin-oracle
	$(VENV)/bin/vaisdc-mj sensing --segments 10 --design-model \
		results/docs-gap/id-axial/design_model.json \
		--oracle results/docs-gap/lin-oracle/full_state_model.json --out results/docs-gap/sensing
	$(VENV)/bin/vaisdc-mj compare --scenario runout --controllers $(FILTERS) --no-figures \
		--out results/docs-gap/cmp-paper
	$(VENV)/bin/vaisdc-mj compare --config examples/noisy_runout.toml --seed 3 \
		--controllers $(FILTERS) --no-figures --out results/docs-gap/cmp-noisy
	$(VENV)/bin/vaisdc-mj compare --scenario runout --plant mujoco --segments 10 \
		--design-model results/docs-gap/id-axial/design_model.json --controllers $(FILTERS) \
		--no-figures --out results/docs-gap/cmp-mujoco
	for m in $(SENSOR_MODELS); do $(VENV)/bin/vaisdc-mj compare \
		--config examples/sensor_models/$$m.toml --plant mujoco --segments 10 --controllers lqg \
		--sensors encoder,base-moment --design-model results/docs-gap/id-axial/design_model.json \
		--no-figures --out results/docs-gap/sm-$$m || exit 1; done
	$(VENV)/bin/vaisdc-mj envelope --controllers pid,lqr,mpc --plant paper \
		--out results/docs-gap/env-paper
	$(VENV)/bin/vaisdc-mj envelope --controllers lqr,mpc --plant mujoco --segments 10 \
		--base clamped --design-model results/docs-gap/id-axial/design_model.json --seeds 4 \
		--out results/docs-gap/env-mujoco
	$(VENV)/bin/vaisdc-mj docs --report results/report $(foreach s,$(DOC_STUDIES),--study results/docs-gap/$(s)) \
		--bench results/bench/mpc.json --bench results/bench/sim.json \
		--bench results/bench/eval.json

bench-render: venv system-deps
	$(VENV)/bin/vaisdc-mj bench render --out results/bench/render.json

# Short clips with each backend, each in its own process, then checked: what CI runs
# and what .github/workflows/render.yml runs on a stock runner.
CLIP_ARGS := --scenario runout --controllers pid,lqr,mpc --segments 1 --duration 2 --width 240 --height 180 --fps 15
ci-render: venv system-deps
	MUJOCO_GL=egl $(VENV)/bin/vaisdc-mj render $(CLIP_ARGS) --out results/ci/egl.mp4
	$(VENV)/bin/vaisdc-mj check-video results/ci/egl.mp4 --frames 30 --width 720 --height 320 --fps 15
	MUJOCO_GL=osmesa $(VENV)/bin/vaisdc-mj render $(CLIP_ARGS) --out results/ci/osmesa.mp4
	$(VENV)/bin/vaisdc-mj check-video results/ci/osmesa.mp4 --frames 30 --width 720 --height 320 --fps 15

claims: venv
	$(VENV)/bin/vaisdc-mj claims --out results/claims

clean:
	rm -rf results .pytest_cache .ruff_cache
