"""The doors: entry-point plug-ins, run-time registration, the controller contract."""

import os
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import numpy as np
import pytest

from vaisdc_mj.controllers import CONTROLLERS, ControllerEntry, make_controller, register_controller
from vaisdc_mj.controllers.base import ControlInfo, Controller, check_state
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.model.plugins import Registry
from vaisdc_mj.sim.conformance import ControllerContractError, assert_conforms, check_controller

ROOT = Path(__file__).resolve().parents[2]

PLUGIN = '''
from vaisdc_mj.controllers.base import ControlInfo, Controller, check_state
from vaisdc_mj.sim.scenarios import ConstantForce, Scenario


class Hold(Controller):
    def reset(self):
        pass

    def __call__(self, obs):
        z = check_state(obs.z, obs.t)
        return 50.0 * z[1] + 15.0 * z[3], ControlInfo()


def make_hold(model, dt):
    """A test plug-in: PD on theta."""
    return Hold()


steady = Scenario(name="steady", force=ConstantForce(1.5), duration=1.0)
'''


def _fake_dist(tmp: Path, entry_points: str, module: str = PLUGIN) -> dict[str, str]:
    # A distribution as pip leaves one: its module and a .dist-info with entry_points.txt.
    (tmp / "fake_plugin.py").write_text(module)
    info = tmp / "fake_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(textwrap.dedent(entry_points))
    env = dict(os.environ, PYTHONPATH=str(tmp))
    env.pop("VAISDC_NO_PLUGINS", None)
    return env


def _cli(args, env, cwd):
    return subprocess.run(
        [sys.executable, "-m", "vaisdc_mj", *args], env=env, cwd=cwd, capture_output=True, text=True
    )


GOOD = """
[vaisdc_mj.controllers]
hold = fake_plugin:make_hold
[vaisdc_mj.scenarios]
steady = fake_plugin:steady
"""


def test_an_installed_plug_in_is_listed_checked_and_run(tmp_path):
    env = _fake_dist(tmp_path, GOOD)
    r = _cli(["list"], env, tmp_path)
    assert r.returncode == 0, r.stderr
    assert "hold" in r.stdout and "A test plug-in: PD on theta." in r.stdout
    assert "steady" in r.stdout.split("scenarios:")[1]
    r = _cli(["check-controller", "hold", "--duration", "0.4"], env, tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "conforms to the contract" in r.stdout
    out = tmp_path / "cmp"
    r = _cli(
        [
            "compare",
            "--scenario",
            "steady",
            "--controllers",
            "hold,lqr",
            "--no-figures",
            "--out",
            str(out),
        ],
        env,
        tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert "hold" in r.stdout and (out / "metrics.json").is_file()
    import json

    prov = json.loads((out / "provenance.json").read_text())
    assert prov["plugins"]["controller"][0]["distribution"] == "fake-plugin"


@pytest.mark.parametrize(
    ("entry_points", "module", "words"),
    [
        (
            "[vaisdc_mj.controllers]\nlqr = fake_plugin:make_hold\n",
            PLUGIN,
            "repeats a built-in controller's name",
        ),
        (
            "[vaisdc_mj.controllers]\nbroken = fake_plugin:make_hold\n",
            "import nowhere_at_all\n",
            "failed to load: ModuleNotFoundError",
        ),
        (
            "[vaisdc_mj.controllers]\nodd = fake_plugin:steady\n",
            PLUGIN,
            "expected a ControllerEntry",
        ),
    ],
)
def test_a_bad_plug_in_is_one_line_naming_its_distribution(tmp_path, entry_points, module, words):
    env = _fake_dist(tmp_path, entry_points, module)
    name = entry_points.split("\n")[1].split(" =")[0]
    r = _cli(["compare", "--controllers", name, "--out", str(tmp_path / "o")], env, tmp_path)
    assert r.returncode == 2, r.stderr
    err = [line for line in r.stderr.splitlines() if not line.startswith("[vaisdc-mj]")]
    assert len(err) == 1 and words in err[0] and "fake-plugin 0.1" in err[0], r.stderr
    assert not (tmp_path / "o").exists()


def test_no_plugins_switch_hides_them(tmp_path):
    env = _fake_dist(tmp_path, GOOD)
    env["VAISDC_NO_PLUGINS"] = "1"
    r = _cli(["list"], env, tmp_path)
    assert r.returncode == 0 and "hold" not in r.stdout


class _Zero(Controller):
    def reset(self):
        pass

    def __call__(self, obs):
        check_state(obs.z, obs.t)
        return 0.0, ControlInfo()


def test_register_controller_in_process(monkeypatch):
    monkeypatch.setattr(CONTROLLERS, "_entries", dict(CONTROLLERS._entries))
    register_controller("zero-test", lambda model, dt: _Zero(), "u = 0")
    from vaisdc_mj.model.design import PaperDesignModel

    ctrl = make_controller("zero-test", PaperDesignModel(), 0.02)
    assert ctrl.name == "zero-test" and ctrl(_obs())[0] == 0.0
    with pytest.raises(ConfigError, match="already registered"):
        register_controller("zero-test", lambda model, dt: _Zero())
    with pytest.raises(ConfigError, match="name 'a,b' is invalid"):
        register_controller("a,b", lambda model, dt: _Zero())
    with pytest.raises(ConfigError, match="has no settings"):
        make_controller("zero-test", PaperDesignModel(), 0.02, {"gain": 1.0})


def _obs(theta=0.1):
    from vaisdc_mj.controllers.base import Observation

    return Observation(0.0, np.array([0.0, theta, 0.0, 0.0]), 2.0)


def test_registry_names_without_loading():
    loaded = []
    reg = Registry("thing", "vaisdc_mj.no_such_group", {"a": 1})
    reg.register("b", 2)
    assert list(reg) == ["a", "b"] and "b" in reg and not loaded
    with pytest.raises(ConfigError, match="already registered"):
        reg.register("a", 3)


# -- the contract, over every built-in controller and against broken ones ------------


@pytest.mark.parametrize(
    "name",
    sorted(
        n
        for n in CONTROLLERS
        if CONTROLLERS.is_builtin(n) and not n.startswith("vae") and n != "lqg-strain"
    ),
)
def test_every_builtin_controller_meets_the_contract(name):
    # (The VAE variants need a checkpoint: tests/controllers/test_vae.py; lqg-strain a base-moment model.)
    assert_conforms(name, duration=0.4)


class _HidesNaN(_Zero):
    def __call__(self, obs):
        return 1.0, ControlInfo()


class _Leaky(_Zero):
    def __init__(self):
        self.k = 0

    def reset(self):
        pass  # forgets nothing

    def __call__(self, obs):
        check_state(obs.z, obs.t)
        self.k += 1
        return 0.001 * self.k, ControlInfo()


@pytest.mark.parametrize(
    ("factory", "failed"),
    [
        (lambda m, dt: _HidesNaN(), "NaN state"),
        (lambda m, dt: _Leaky(), "reset"),
        (lambda m, dt: object(), "interface"),
        (lambda m, dt: 1 / 0, "builds"),
    ],
)
def test_the_contract_check_can_fail(factory, failed):
    rep = check_controller(factory, duration=0.4)
    assert not rep.passed
    assert [c for c, ok, _ in rep.rows if not ok][0] == failed
    with pytest.raises(ControllerContractError, match=failed):
        assert_conforms(factory, duration=0.4)


def test_entry_with_settings_gets_them_checked(monkeypatch):
    import dataclasses

    @dataclasses.dataclass(frozen=True)
    class Gains:
        kp: float = 1.0

    class P(_Zero):
        def __init__(self, s):
            self.s = s

        def __call__(self, obs):
            return self.s.kp * check_state(obs.z, obs.t)[1], ControlInfo()

    monkeypatch.setattr(CONTROLLERS, "_entries", dict(CONTROLLERS._entries))
    register_controller("p-test", ControllerEntry(lambda m, dt, s: P(s), Gains, "P"))
    from vaisdc_mj.model.design import PaperDesignModel

    ctrl = make_controller("p-test", PaperDesignModel(), 0.02, {"kp": 3.0})
    assert ctrl(_obs(0.1))[0] == pytest.approx(0.3)
    with pytest.raises(ConfigError, match="kq"):
        make_controller("p-test", PaperDesignModel(), 0.02, {"kq": 3.0})


# -- the distribution -------------------------------------------------------------------


def test_every_package_folder_is_in_the_distribution():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    dirs = cfg["package-dir"]
    found = {"vaisdc_mj.models"}
    for folder, pkg in (("vaisdc_mj", "vaisdc_mj"), ("controllers", "vaisdc_mj.controllers")):
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder).parts
            found.add(".".join([pkg, *rel]))
    assert listed == found
    assert dirs == {"vaisdc_mj.controllers": "controllers", "vaisdc_mj.models": "models"}
