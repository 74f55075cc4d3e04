"""The GL backend's choice, called directly in fresh processes (it is made once, at import)."""

import json
import os
import subprocess
import sys

import pytest

from vaisdc_mj.sim import gl

PROBE = """
import json
import vaisdc_mj.sim.gl as gl
out = {"env": __import__("os").environ.get("MUJOCO_GL")}
try:
    gl.check_environment()
    out["backend"] = gl.require_backend()[0]
except Exception as e:
    out["error"] = f"{type(e).__name__}: {e}"
print(json.dumps(out))
"""


def _probe(**env) -> dict:
    base = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    r = subprocess.run(
        [sys.executable, "-c", PROBE], env={**base, **env}, capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_unset_it_picks_the_first_backend_that_loads():
    want = next((b for b in gl.BACKENDS if gl.backend_available(b)), None)
    got = _probe()
    if want is None:
        assert "no off-screen GL backend found" in got["error"]
    else:
        assert got["backend"] == want and got["env"] == want


@pytest.mark.parametrize("backend", gl.BACKENDS)
def test_a_named_backend_is_honoured(backend):
    assert _probe(MUJOCO_GL=backend)["backend"] == backend


def test_a_bad_or_conflicting_setting_is_one_line():
    bad = _probe(MUJOCO_GL="glfw")
    assert bad["error"] == (
        "ConfigError: MUJOCO_GL='glfw' is not an off-screen backend; expected one of: egl, osmesa"
    )
    assert bad["env"] == "disable"  # (mujoco stays importable, so this is what one sees)
    clash = _probe(MUJOCO_GL="egl", PYOPENGL_PLATFORM="osmesa")
    assert "conflicts with MUJOCO_GL='egl'" in clash["error"] and "\n" not in clash["error"]


def test_a_child_process_renders_with_the_backend_it_is_given(monkeypatch):
    monkeypatch.setenv("PYOPENGL_PLATFORM", "egl")
    env = gl.subprocess_env("osmesa")
    assert env["MUJOCO_GL"] == "osmesa" and "PYOPENGL_PLATFORM" not in env
