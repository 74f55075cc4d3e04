"""The floor plan: layers without cycles, no private imports, controllers free of MuJoCo."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: Source folder -> the package it installs as (pyproject.toml's package-dir).
FOLDERS = {"vaisdc_mj": "vaisdc_mj", "controllers": "vaisdc_mj.controllers"}
PACKAGES = ("vaisdc_mj",)


def _modules() -> dict[str, Path]:
    out = {}
    for folder, pkg in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = list(path.relative_to(ROOT / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([pkg, *parts])] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path):
    """(imported module, imported names) for every import in the file, lazy ones included."""
    tree = ast.parse(path.read_text())
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, []
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            yield base, [a.name for a in node.names]


def _project_edges(name: str, path: Path) -> set[str]:
    edges = set()
    for mod, names in _imports(name, path):
        if mod.split(".")[0] not in PACKAGES:
            continue
        targets = [f"{mod}.{n}" for n in names if f"{mod}.{n}" in MODULES] or [mod]
        for t in targets:
            while t not in MODULES and "." in t:
                t = t.rpartition(".")[0]
            if t in MODULES and t != name:
                edges.add(t)
    return edges


def test_no_import_cycle():
    graph = {m: _project_edges(m, p) for m, p in MODULES.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                cycle = stack[stack.index(n) :] + [n]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_no_private_name_is_imported_across_modules():
    bad = []
    for name, path in MODULES.items():
        for mod, names in _imports(name, path):
            if mod.split(".")[0] not in PACKAGES:
                continue
            bad += [
                f"{name}: from {mod} import {n}"
                for n in names
                if n.startswith("_") and not n.startswith("__")
            ]
            if any(part.startswith("_") and part != "__init__" for part in mod.split(".")):
                bad.append(f"{name}: import {mod}")
    assert not bad, bad


#: The layers, bottom first: a module imports only from its own layer and those below.
LAYERS = (
    ("model", ("vaisdc_mj", "vaisdc_mj.model")),
    ("controllers", ("vaisdc_mj.controllers",)),
    ("sim", ("vaisdc_mj.sim",)),
    ("media", ("vaisdc_mj.media",)),
    ("studies", ("vaisdc_mj.studies",)),
    ("bench", ("vaisdc_mj.bench",)),
    ("cli", ("vaisdc_mj.cli", "vaisdc_mj.__main__")),
)


def _layer(module: str) -> int:
    best = None
    for i, (_, prefixes) in enumerate(LAYERS):
        for pre in prefixes:
            if module == pre or module.startswith(pre + "."):
                if best is None or len(pre) > best[1]:
                    best = (i, len(pre))
    assert best is not None, f"{module} is in no layer"
    return best[0]


def test_every_module_is_in_a_layer_folder():
    flat = [m for m in MODULES if m.count(".") == 1 and m.startswith("vaisdc_mj.")]
    assert sorted(flat) == [
        "vaisdc_mj.__main__",
        "vaisdc_mj.bench",
        "vaisdc_mj.cli",
        "vaisdc_mj.controllers",
        "vaisdc_mj.media",
        "vaisdc_mj.model",
        "vaisdc_mj.sim",
        "vaisdc_mj.studies",
    ]
    for m in MODULES:
        _layer(m)


def test_a_layer_imports_only_from_the_layers_below():
    bad = []
    for name, path in MODULES.items():
        for dep in _project_edges(name, path):
            if _layer(dep) > _layer(name):
                bad.append(
                    f"{name} ({LAYERS[_layer(name)][0]}) imports {dep} ({LAYERS[_layer(dep)][0]})"
                )
    assert not bad, bad


def test_controllers_depend_only_on_the_model_layer():
    for name, path in MODULES.items():
        if _layer(name) != 1:
            continue
        for dep in _project_edges(name, path):
            assert _layer(dep) <= 1, f"{name} imports {dep}"


def test_importing_the_model_layer_and_the_controllers_has_no_side_effects():
    # No MuJoCo, no dm_control, no GL probing (MUJOCO_GL left as it was), no torch.
    names = [m for m in MODULES if _layer(m) <= 1]
    code = (
        "import importlib, os, sys\n"
        "os.environ.pop('MUJOCO_GL', None)\n"
        f"for m in {names!r}: importlib.import_module(m)\n"
        "bad = sorted(k for k in sys.modules if k.split('.')[0] in ('mujoco', 'dm_control', 'torch'))\n"
        "print(','.join(bad) + '|' + os.environ.get('MUJOCO_GL', ''))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "|"


def test_no_line_is_kept_from_the_formatter():
    # Long argument lists go into settings objects, not past the formatter (issue 38).
    marker = "# fmt: " + "skip"  # (spelled apart: this file holds no marker itself)
    found = [
        f"{p.relative_to(ROOT)}:{i}"
        for folder in ("vaisdc_mj", "controllers", "tests", "examples")
        for p in sorted((ROOT / folder).rglob("*.py"))
        for i, line in enumerate(p.read_text().splitlines(), 1)
        if marker in line
    ]
    assert not found, found


def test_no_module_name_repeats_across_folders():
    # A name says its room: one `robust`, one `render`, one `batch` (issue 38).
    names: dict[str, list[str]] = {}
    for m in MODULES:
        leaf = m.rsplit(".", 1)[-1]
        if leaf not in ("__init__", "__main__") and m.count(".") > 1:
            names.setdefault(leaf, []).append(m)
    assert not {k: v for k, v in names.items() if len(v) > 1}


#: The studies layer's inner floors, bottom first (issue 38): building design models, then
#: running closed loops, then the VAE's study, then the studies, with the report on top.
STUDY_FLOORS = (
    ("designing", ("vaisdc_mj.studies.designing",)),
    ("runs", ("vaisdc_mj.studies.runs",)),
    ("vae", ("vaisdc_mj.studies.vae",)),
    ("analyses", ("vaisdc_mj.studies.analyses",)),
    (
        "report",
        ("vaisdc_mj.studies.report", "vaisdc_mj.studies.docgen", "vaisdc_mj.studies.docblocks"),
    ),
)


def _study_floor(module: str) -> int | None:
    for i, (_, prefixes) in enumerate(STUDY_FLOORS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return i
    return None


def test_every_study_module_is_on_an_inner_floor():
    loose = [m for m in MODULES if m.startswith("vaisdc_mj.studies.") and _study_floor(m) is None]
    assert not loose, loose


def test_a_study_floor_imports_only_from_the_floors_below():
    bad = []
    for name, path in MODULES.items():
        floor = _study_floor(name)
        if floor is None:
            continue
        for dep in _project_edges(name, path):
            below = _study_floor(dep)
            if below is not None and below > floor:
                bad.append(
                    f"{name} ({STUDY_FLOORS[floor][0]}) imports {dep} ({STUDY_FLOORS[below][0]})"
                )
    assert not bad, bad


def test_no_function_over_60_lines_without_its_reason():
    # A long function says why it is long: a "Long: ..." paragraph in its docstring.
    long = []
    for name, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                if node.end_lineno - node.lineno + 1 > 60:
                    if "Long: " not in (ast.get_docstring(node) or ""):
                        long.append(f"{name}.{node.name}")
    assert not long, long


#: The test folders, one per layer of the package (and the house's own checks).
TEST_LAYERS = ("model", "controllers", "sim", "media", "studies", "bench", "cli", "house")


def test_the_tests_sit_by_layer():
    tests = ROOT / "tests"
    loose = sorted(p.name for p in tests.glob("test_*.py"))
    assert not loose, f"tests outside a layer folder: {loose}"
    for path in tests.rglob("test_*.py"):
        assert path.parent.name in TEST_LAYERS, path
