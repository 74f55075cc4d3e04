"""The floor plan's doors and its one closed loop: plant contract, toy plant, known defects."""

import json
import math
import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vaisdc_mj.cli import main
from vaisdc_mj.model.errors import ConfigError, NumericalError
from vaisdc_mj.sim.plants import PLANTS, PlantEntry, PlantState, make_plant
from vaisdc_mj.sim.scenarios import ConstantForce, LinearForce, Scenario, get_scenario

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from toy_plant import ToyPlant, ToySettings  # noqa: E402

SHORT = Scenario(force=LinearForce(a=0.5, b=1.0), initial_state=(0.0, 0.1, 0.0, 0.0), duration=0.2)


def _err(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    return [line for line in err if not line.startswith("[vaisdc-mj]")]


@pytest.fixture
def toy(monkeypatch):
    entry = PlantEntry(ToySettings, lambda s, model: ToyPlant(s, model), "toy: linear ZOH", True)
    monkeypatch.setitem(PLANTS, "toy", entry)
    return entry


# -- the plant contract, over every registered plant ------------------------------------


@pytest.mark.parametrize("kind", sorted(PLANTS))
def test_plant_contract(kind):
    plant = make_plant(kind)
    with pytest.raises(RuntimeError, match="before reset"):
        plant.step(0.0)
    s0 = plant.reset(SHORT)
    assert isinstance(s0, PlantState) and s0.z.shape == (4,) and np.all(np.isfinite(s0.z))
    np.testing.assert_allclose(s0.z, SHORT.initial_state, atol=1e-6)
    assert s0.t == 0.0 and s0.f_true == pytest.approx(SHORT.force(0.0))
    s1 = plant.step(0.5)
    assert s1.t == pytest.approx(SHORT.dt) and s1.z.shape == (4,) and np.all(np.isfinite(s1.z))
    assert s1.f_true == pytest.approx(SHORT.force(SHORT.dt))
    with pytest.raises(NumericalError, match="not finite"):
        plant.step(float("nan"))
    lo, hi = plant.input_limits
    assert lo < 0 < hi
    d = plant.describe()
    assert d["kind"] == kind
    json.dumps(d)  # JSON-ready
    p = plant.design_params
    assert p.M > 0 and p.m > 0 and p.l > 0


def test_force_is_applied_once_per_physics_step_on_both_mujoco_paths():
    """MujocoPlant and the suite's Physics see f(t) at every physics step, not once a period."""
    from vaisdc_mj.sim import suite
    from vaisdc_mj.sim.plants.chain import ChainLayout

    plant = make_plant("mujoco")
    ts, dt = plant.timestep, SHORT.dt
    n = round(dt / ts)
    assert n > 1
    plant.reset(SHORT)
    plant.step(0.0)
    lay = plant.layout
    # The press holds the force of the period's last physics step, not of its first.
    assert plant.data.ctrl[lay.press] == pytest.approx(SHORT.force((n - 1) * ts))

    env = suite.load("soft_tool", "linear_force", task_kwargs={"random": 0, "time_limit": 0.2})
    env.reset()
    env.step(np.zeros(1))
    lay = ChainLayout.from_model(env.physics.model.ptr)
    f = env.task.force
    assert env.physics.data.ctrl[lay.press] == pytest.approx(f((n - 1) * ts))
    assert env.physics.data.ctrl[lay.press] != pytest.approx(f(0.0))


def test_actuator_range_comes_from_the_mjcf_and_clipping_is_counted():
    from vaisdc_mj.controllers import make_controller
    from vaisdc_mj.sim.metrics import compute_metrics
    from vaisdc_mj.sim.simulation import simulate

    plant = make_plant("mujoco", PLANTS["mujoco"].settings(segments=1))
    m, lay = plant.model, plant.layout
    g = float(m.actuator_gear[lay.motor, 0])
    assert plant.input_limits == tuple(g * float(v) for v in m.actuator_ctrlrange[lay.motor])
    sc = get_scenario("linear")
    sc = Scenario(force=sc.force, initial_state=sc.initial_state, duration=0.4)
    ctrl = make_controller("pid-literal", plant.design_model, sc.dt)  # the paper's unbounded PID
    tr = simulate(plant, ctrl, sc)
    assert np.max(np.abs(tr.u_command)) > plant.input_limits[1]  # it asks for more...
    assert np.max(np.abs(tr.u)) <= plant.input_limits[1]  # ...the motor gives what it can
    assert tr.input_clipped == int(np.sum(np.abs(tr.u_command) > plant.input_limits[1]))
    assert compute_metrics(tr)["input_clipped"] == tr.input_clipped > 0


# -- a new plant: one module and one registry entry -------------------------------------


def test_a_toy_plant_needs_one_module_and_one_entry(toy, capsys, tmp_path):
    from vaisdc_mj.studies.runs.experiment import config_from_mapping, run_compare

    cfg = config_from_mapping(
        {"plant": {"kind": "toy", "gain": 1.0}}, scenario="linear", controllers=("lqr", "mpc")
    )
    metrics, trajs = run_compare(cfg, None, figures=False)
    assert metrics["plant"]["kind"] == "toy"
    assert all(m["stable"] for m in metrics["controllers"].values())
    # Close to the nonlinear paper plant near the upright: the linearisation is the plant.
    paper, ptr = run_compare(config_from_mapping({}, scenario="linear", controllers=("lqr",)))
    assert np.max(np.abs(trajs["lqr"].z[:, 1] - ptr["lqr"].z[:, 1])) < 0.01
    assert main(["list"]) == 0
    assert "toy" in capsys.readouterr().out
    out = tmp_path / "cmp"
    assert (
        main(
            ["compare", "--plant", "toy", "--controllers", "lqr", "--out", str(out), "--no-figures"]
        )
        == 0
    )
    assert json.loads((out / "metrics.json").read_text())["config"]["plant"] == "toy"


@pytest.mark.parametrize(
    ("command", "capability"),
    [(["linearize"], "mjmodel"), (["render"], "mjmodel"), (["gap", "--segments", "1"], "chain")],
)
def test_a_command_a_plant_cannot_serve_names_the_missing_capability(
    toy, capsys, tmp_path, command, capability
):
    out = tmp_path / ("v.mp4" if command[0] == "render" else "out")
    assert main([*command, "--plant", "toy", "--out", str(out)]) == 2
    err = "\n".join(_err(capsys))
    assert (
        len(err.splitlines()) == 1
        and f"capability {capability!r}" in err
        and "plant 'toy' lacks it" in err
    )
    assert "plants that have it: mujoco" in err and not out.exists()


def test_identify_and_make_dataset_run_on_the_toy_plant(toy, capsys, tmp_path):
    from vaisdc_mj.model.design_files import load_design_model
    from vaisdc_mj.studies.vae.dataset import load_dataset

    assert (
        main(["identify", "--plant", "toy", "--forces", "1,2", "--out", str(tmp_path / "id")]) == 0
    )
    model = load_design_model(tmp_path / "id" / "design_model.json")
    assert model.meta["plant"]["kind"] == "toy" and model.forces.tolist() == [1.0, 2.0]
    # The toy is the paper model linearised: the identified ZOH is the exact one.
    from vaisdc_mj.model.design import PaperDesignModel

    Ad, _ = PaperDesignModel().discrete(2.0, 0.02)
    assert np.max(np.abs(model.Ad[1] - Ad)) < 1e-3
    ds = tmp_path / "ds"
    assert (
        main(
            [
                "make-dataset",
                "--plant",
                "toy",
                "--episodes",
                "4",
                "--duration",
                "0.5",
                "--out",
                str(ds),
            ]
        )
        == 0
    )
    data = load_dataset(next(ds.glob("*.npz")))
    assert data.condition.shape[0] > 0
    assert main(["make-dataset", "--plant", "toy", "--segments", "3", "--out", str(ds)]) == 2
    assert "--segments applies to --plant mujoco only" in "\n".join(_err(capsys))


# -- one closed loop ---------------------------------------------------------------------


def test_render_runs_mpc_preview_on_the_trajectory_of_compare():
    from vaisdc_mj.controllers import make_controller
    from vaisdc_mj.media.render import record
    from vaisdc_mj.studies.runs.experiment import config_from_mapping, run_compare

    sc = get_scenario("runout", seed=3)
    sc = Scenario(name="runout", force=sc.force, initial_state=sc.initial_state, duration=2.0)
    cfg = config_from_mapping(
        {"plant": {"kind": "mujoco", "segments": 1}}, controllers=("mpc-preview",)
    )
    import dataclasses

    cfg = dataclasses.replace(cfg, scenario=sc)
    _, trajs = run_compare(cfg, None, figures=False)
    plant = make_plant("mujoco", cfg.plant_settings)
    rec = record(plant, make_controller("mpc-preview", plant.design_model, sc.dt), sc)
    assert len(rec.theta) == len(trajs["mpc-preview"].t) == sc.n_steps + 1
    np.testing.assert_allclose(rec.theta, trajs["mpc-preview"].z[:, 1], atol=1e-9, rtol=0)
    np.testing.assert_array_equal(rec.u[:-1], trajs["mpc-preview"].u)
    assert rec.qpos.shape == (sc.n_steps + 1, plant.model.nq)


def test_evaluate_records_the_prescribed_and_the_measured_force_apart():
    from vaisdc_mj.controllers import make_controller
    from vaisdc_mj.sim import suite
    from vaisdc_mj.sim.suite.plant import SuitePlant
    from vaisdc_mj.studies.runs.evaluate import run_episode

    env = suite.load("soft_tool", "runout_force", task_kwargs={"random": 2, "time_limit": 1.0})
    plant = SuitePlant(env, 1.0)
    ctrl = make_controller("lqr", plant.design_model, float(env.control_timestep()))
    ret, tr = run_episode(plant, ctrl)
    assert tr.completed and tr.n_steps == 50 and tr.reward is not None
    assert ret == pytest.approx(float(np.sum(tr.reward)))
    np.testing.assert_allclose(tr.f, env.task.force.values(tr.t))  # prescribed
    assert not np.allclose(tr.f[:-1], tr.f_measured)  # the touch sensor is a measurement


# -- bad input: one line, exit 2, before any work ---------------------------------------


def test_unknown_mujoco_gl_is_one_line(tmp_path):
    env = {**os.environ, "MUJOCO_GL": "vulkan"}
    env.pop("PYOPENGL_PLATFORM", None)
    for args in (
        ["compare", "--plant", "mujoco", "--out", str(tmp_path / "c")],
        ["render", "--out", str(tmp_path / "v.mp4")],
    ):
        r = subprocess.run(
            [sys.executable, "-m", "vaisdc_mj", *args],
            env=env,
            cwd=ROOT,
            capture_output=True,
            text=True,
        )
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1, r.stderr
        assert "MUJOCO_GL='vulkan'" in lines[0] and "egl, osmesa" in lines[0]
    assert not (tmp_path / "c").exists()


def test_check_video_on_a_file_that_is_not_a_video(capsys, tmp_path):
    bad = tmp_path / "clip.mp4"
    bad.write_text("not a video\n")
    args = ["--frames", "3", "--width", "8", "--height", "8", "--fps", "1"]
    assert main(["check-video", str(bad), *args]) == 2
    lines = _err(capsys)
    assert len(lines) == 1 and "not a readable video" in lines[0]


def test_sweep_report_on_a_file_that_is_not_a_database(capsys, tmp_path):
    bad = tmp_path / "runs.sqlite"
    bad.write_text("hello\n" * 100)
    assert main(["sweep-report", "--db", str(bad), "--out", str(tmp_path / "r")]) == 2
    lines = _err(capsys)
    assert len(lines) == 1 and "not a sweep database" in lines[0]
    assert not (tmp_path / "r").exists()
    other = tmp_path / "other.sqlite"
    sqlite3.connect(other).execute("CREATE TABLE t (x)").connection.commit()
    assert main(["sweep-report", "--db", str(other), "--out", str(tmp_path / "r")]) == 2


@pytest.mark.parametrize(
    "doc", ['controllers = ["pid", 3]', "[controllers]\nuse = [1.5]", 'controllers = "pid"']
)
def test_a_controller_list_holding_a_number_is_refused(capsys, tmp_path, doc):
    cfg = tmp_path / "c.toml"
    cfg.write_text(doc + "\n")
    assert main(["compare", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    lines = _err(capsys)
    assert len(lines) == 1 and "controller" in lines[0]
    assert not (tmp_path / "o" / "metrics.json").exists()


def test_claims_checks_the_vae_before_running(capsys, tmp_path):
    broken = tmp_path / "broken.ckpt"
    broken.write_bytes(b"\x00" * 200)
    out = tmp_path / "claims"
    assert main(["claims", "--vae", str(broken), "--out", str(out)]) == 2
    lines = _err(capsys)
    assert len(lines) == 1 and "corrupted" in lines[0]
    assert not (out / "linear").exists()  # no scenario was run


def test_a_force_outside_the_press_range_is_refused(capsys, tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        '[scenario]\npreset = "constant"\n[scenario.force]\nkind = "constant"\nvalue = 1e7\n'
    )
    out = tmp_path / "o"
    args = ["compare", "--config", str(cfg), "--plant", "mujoco", "--controllers", "lqr"]
    assert main([*args, "--out", str(out)]) == 2
    lines = _err(capsys)
    assert len(lines) == 1 and "10000000" in lines[0] and "press" in lines[0]
    assert not (out / "metrics.json").exists()
    plant = make_plant("mujoco")
    with pytest.raises(ConfigError, match="press"):
        plant.reset(Scenario(force=ConstantForce(value=-1.0), initial_state=(0, 0.1, 0, 0)))


def test_every_command_writes_its_provenance(tmp_path):
    out = tmp_path / "cmp"
    assert (
        main(
            [
                "compare",
                "--controllers",
                "lqr",
                "--seed",
                "3",
                "--scenario",
                "runout",
                "--out",
                str(out),
                "--no-figures",
            ]
        )
        == 0
    )
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["command"] == "compare" and prov["seed"] == 3
    assert prov["config"]["controllers"] == ["lqr"] and "numpy" in prov["versions"]
    assert len(prov["config_hash"]) == 64
    ev = tmp_path / "env"
    assert main(["envelope", "--controllers", "lqr", "--iterations", "1", "--out", str(ev)]) == 0
    assert json.loads((ev / "provenance.json").read_text())["config"]["plant"] == "paper"
    assert not math.isnan(1.0)


def test_a_collapsed_run_does_not_set_the_angle_scale(tmp_path):
    from vaisdc_mj.media.figures import plot_comparison, theta_scale
    from vaisdc_mj.studies.runs.experiment import config_from_mapping, run_compare

    cfg = config_from_mapping({}, scenario="linear", controllers=("lqr", "mpc", "mpc-literal"))
    _, trajs = run_compare(cfg, None, figures=False)
    lim, collapsed = theta_scale(trajs)
    assert collapsed == {"mpc-literal"}
    up = max(float(np.max(np.abs(trajs[n].z[:, 1]))) for n in ("lqr", "mpc"))
    assert lim == pytest.approx(1.2 * up) and lim < 0.5 < np.max(
        np.abs(trajs["mpc-literal"].z[:, 1])
    )
    assert len(plot_comparison(trajs, tmp_path, "linear", cfg.model)) == 6


def test_home_keyframe_is_the_straight_tool_touching_the_tissue():
    import mujoco

    for kw in ({"segments": 1}, {"segments": 6}, {"segments": 3, "tissue": "ideal"}):
        plant = make_plant("mujoco", PLANTS["mujoco"].settings(**kw))
        m = plant.model
        key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
        assert key >= 0 and np.all(m.key_qpos[key] == 0.0) and m.key_qpos.shape[1] == m.nq
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, key)
        mujoco.mj_forward(m, d)
        G = mujoco.mjtObj.mjOBJ_GEOM
        tip = mujoco.mj_name2id(m, G, "tip_geom")
        assert d.geom_xpos[tip][0] == pytest.approx(0.0, abs=1e-12)  # straight, at the origin
        if kw.get("tissue") != "ideal":
            face = mujoco.mj_name2id(m, G, "tissue_geom")
            gap = (d.geom_xpos[face][2] - m.geom_size[face][2]) - (
                d.geom_xpos[tip][2] + m.geom_size[tip][0]
            )
            assert gap == pytest.approx(0.0, abs=1e-9)
