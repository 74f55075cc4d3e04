"""The MPC benchmark's record: every row measured, targets and verdicts present (no timing asserted)."""

import json

from vaisdc_mj.bench.mpc_bench import TARGETS
from vaisdc_mj.cli import main


def test_bench_mpc_writes_a_complete_record(tmp_path, capsys):
    out = tmp_path / "mpc.json"
    assert main(["bench", "mpc", "--repeats", "1", "--out", str(out)]) == 0
    rec = json.loads(out.read_text())
    res = rec["results"]
    for key in (
        "osqp_mpc",
        "osqp_mpc_sparse",
        "osqp_mpc_public_api",
        "osqp_floor",
        "lqr",
        "scipy_mpc_finite_difference",
        "scipy_mpc_exact",
    ):
        assert res[key]["median_us"] > 0 and res[key]["p99_us"] >= res[key]["median_us"]
        assert res[key]["n"] > 0
    assert res["osqp_mpc"]["n"] == rec["setup"]["replayed_steps"]
    assert rec["setup"]["mpc_settings"]["formulation"] == "condensed"
    assert rec["targets"] == TARGETS
    assert set(rec["met"]) >= set(TARGETS) and all(isinstance(v, bool) for v in rec["met"].values())
    # The verdicts follow from the numbers in the same record.
    assert rec["met"]["osqp_step_median_us_max"] == (
        res["osqp_mpc"]["median_us"] <= TARGETS["osqp_step_median_us_max"]
    )
    assert rec["ratios"]["scipy_fd_over_osqp"] == (
        res["scipy_mpc_finite_difference"]["median_us"] / res["osqp_mpc"]["median_us"]
    )


def test_bench_sim_judges_its_target_on_completed_runs_only():
    from vaisdc_mj.bench.sim_bench import bench_sim

    rec = bench_sim(segments=(10,), repeats=1)
    rows = rec["results"]
    judged = rec["judged_on"]["rtf_mpc_contact_n10_min"]
    assert judged is None or rows[judged]["closed_loop"]["mpc"]["completed"]
    for key in rec["not_judged"]:
        assert not rows[key]["closed_loop"]["mpc"]["completed"]
    # The default physics' target: the slower loop of the template's own N = 10 row.
    loops = rows["N10"]["closed_loop"].values()
    assert rows["N10"]["integrator"] == "mjINT_IMPLICITFAST" and rows["N10"]["timestep"] == 0.002
    if all(v["completed"] for v in loops):
        assert rec["rtf_default_physics_n10"] == min(v["real_time_factor"] for v in loops)
        assert rec["met"]["rtf_default_physics_n10_min"] == (rec["rtf_default_physics_n10"] >= 10)
    for r in rows.values():  # each closed loop against bare mj_step, same run
        for loop in r["closed_loop"].values():
            ratio = r["bare_mj_step_per_s"] / loop["physics_steps_per_s"]
            assert loop["over_bare_mj_step"] == ratio and ratio > 0
    # ... and against its own run replayed in one call, which ends where the loop did.
    ob = rec["closed_loop_over_replay"]
    ratios = []
    for key, r in rows.items():
        for name, loop in r["closed_loop"].items():
            assert loop["replay_identical"], (key, name)
            assert loop["over_replay"] == loop["replay_steps_per_s"] / loop["physics_steps_per_s"]
            ratios.append(loop["over_replay"])
    assert ob["worst"] == max(ratios) and ob["best"] == min(ratios)
    assert ob["met"] == (ob["worst"] <= ob["goal_max"])
