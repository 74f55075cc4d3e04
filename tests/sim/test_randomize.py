"""Domain randomisation: drawn per episode, the drawn chain's physics, batched as one at a time."""

import numpy as np
import pytest

from vaisdc_mj.cli import main
from vaisdc_mj.controllers import make_controller
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.randomize import check_randomization, parse_randomization
from vaisdc_mj.sim.scenarios import ScaledForce
from vaisdc_mj.sim.suite.plant import SuitePlant
from vaisdc_mj.sim.suite.task_batch import run_batch
from vaisdc_mj.studies.runs.evaluate import run_episode

SPEC = {
    "bending_stiffness": ["uniform", 0.2, 0.3],
    "tissue_stiffness": ["loguniform", 1500.0, 3000.0],
    "damping_ratio": ["uniform", 0.05, 0.2],
    "force_scale": ["uniform", 0.8, 1.2],
}


def _plant(spec=SPEC, segments=3):
    return SuitePlant.load(
        "soft_tool", "runout_force", {"segments": segments, "time_limit": 0.6, "randomize": spec}
    )


def _numeric(m, name):
    import mujoco

    return float(
        m.numeric_data[m.numeric_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, name)]]
    )


def test_the_drawn_chain_has_the_drawn_physics():
    # Beam theory: every hinge's stiffness is proportional to EI (EI / h inside, 2 EI / h
    # at the clamped root); the contact's direct stiffness (solref[0] = -K / m_eff at a
    # fixed effective mass) is proportional to K; the force profile is scaled.
    plant, nominal = _plant(), _plant(spec=None)
    m0 = nominal.env.physics.model.ptr
    task = plant.env.task
    plant.env.task.random.seed(5)
    plant.begin_episode()
    p, m = task.parameters, plant.env.physics.model.ptr
    hinges = [j for j in range(m.njnt) if m.jnt_type[j] == 3]  # mjJNT_HINGE
    ratio = m.jnt_stiffness[hinges] / m0.jnt_stiffness[hinges]
    ei0 = _numeric(m0, "bending_stiffness")
    np.testing.assert_allclose(ratio, p["bending_stiffness"] / ei0, rtol=1e-12)
    assert _numeric(m, "bending_stiffness") == p["bending_stiffness"]
    assert isinstance(task.force, ScaledForce) and task.force.scale == p["force_scale"]
    assert task.force(1.0) == pytest.approx(p["force_scale"] * task.force.profile(1.0))
    soft = _plant(spec={"tissue_stiffness": ["uniform", 1000.0, 4000.0]})
    soft.env.task.random.seed(5)
    soft.begin_episode()
    k, m = soft.env.task.parameters["tissue_stiffness"], soft.env.physics.model.ptr
    g = int(np.flatnonzero(m.geom_solref[:, 0] != m0.geom_solref[:, 0])[0])
    assert m.geom_solref[g, 0] / m0.geom_solref[g, 0] == pytest.approx(
        k / _numeric(m0, "tissue_stiffness"), rel=1e-12
    )
    # The next episode draws afresh from the nominal chain (nothing carried over).
    plant.begin_episode()
    ratio2 = plant.env.physics.model.ptr.jnt_stiffness[hinges] / m0.jnt_stiffness[hinges]
    np.testing.assert_allclose(ratio2, task.parameters["bending_stiffness"] / ei0, rtol=1e-12)


def test_an_unrandomised_draw_is_kept_and_batched_episodes_equal_one_at_a_time():
    plant, nominal = _plant(), _plant(spec=None)
    seeds = [3, 4, 5]
    for s in seeds:  # the force profile and the initial state are drawn as before
        plant.env.task.random.seed(s)
        nominal.env.task.random.seed(s)
        a, b = plant.begin_episode(), nominal.begin_episode()
        assert a.initial_state == b.initial_state and a.force.profile == b.force
    ctrl = [make_controller("lqr", plant.design_model, 0.02) for _ in seeds]
    batch = run_batch(plant, ctrl, seeds)
    for s, tb in zip(seeds, batch, strict=True):
        plant.env.task.random.seed(s)
        _, ts = run_episode(plant, make_controller("lqr", plant.design_model, 0.02))
        assert ts.plant["parameters"] == tb.plant["parameters"]
        np.testing.assert_array_equal(ts.z, tb.z)
        np.testing.assert_array_equal(ts.u, tb.u)
    assert len({tr.plant["parameters"]["bending_stiffness"] for tr in batch}) == 3


@pytest.mark.parametrize(
    "spec, word",
    [
        ({"tissue_stiffness": ["uniform", -1.0, 3.0]}, "lower bound -1.0; expected > 0"),
        ({"damping_ratio": ["uniform", 0.3, 0.1]}, "above the upper bound"),
        ({"segments": ["uniform", 1, 3]}, "unknown parameter 'segments'"),
        ({"tissue_damping": ["loguniform", 0.0, 3.0]}, "expected > 0"),
        ({"force_scale": ["normal", 1.0, 0.1]}, "kind 'normal'"),
        ({"force_scale": ["uniform", float("nan"), 1.0]}, "not a finite number"),
    ],
)
def test_a_bad_distribution_is_a_one_line_error(spec, word):
    with pytest.raises(ConfigError, match=word):
        check_randomization(spec)


def test_friction_on_the_frictionless_axial_rung_is_refused():
    # Measured: any friction on the axial rung loses contact in the first period.
    with pytest.raises(ConfigError, match="tissue_friction=0.2 on the axial rung"):
        _plant(spec={"tissue_friction": ["uniform", 0.0, 0.2]})
    fixed = SuitePlant.load(
        "soft_tool",
        "runout_force",
        {
            "segments": 3,
            "tissue": "fixed",
            "time_limit": 0.2,
            "randomize": {"tissue_friction": ["uniform", 0.05, 0.5]},
        },
    )
    fixed.begin_episode()
    assert 0.05 <= fixed.env.task.parameters["tissue_friction"] <= 0.5


def test_evaluate_randomized_reports_iqm_with_intervals_and_refuses_bad_input(tmp_path, capsys):
    assert parse_randomization("force_scale=uniform:0.9:1.1") == {
        "force_scale": ["uniform", 0.9, 1.1]
    }
    bad = tmp_path / "bad"
    assert (
        main(
            [
                "evaluate",
                "--task",
                "soft_tool/runout_force",
                "--controller",
                "lqr",
                "--randomize",
                "tissue_stiffness=uniform:-5:10",
                "--out",
                str(bad),
            ]
        )
        == 2
    )
    assert "lower bound -5.0" in capsys.readouterr().err and not bad.exists()
    out = tmp_path / "ev"
    args = [
        "evaluate",
        "--task",
        "soft_tool/runout_force",
        "--controller",
        "lqr",
        "--episodes",
        "4",
        "--time-limit",
        "0.4",
        "--segments",
        "3",
        "--workers",
        "1",
        "--randomize",
        "bending_stiffness=uniform:0.2:0.3",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    import json

    rec = json.loads((out / "evaluation.json").read_text())["controllers"]["lqr"]
    assert rec["iae"]["iqm_ci95"] is not None and rec["return"]["iqm_ci95"] is not None
    drawn = [e["parameters"]["bending_stiffness"] for e in rec["per_episode"]]
    assert len(set(drawn)) == 4 and all(0.2 <= v <= 0.3 for v in drawn)
