"""The MPC benchmark's record: every row measured, targets and verdicts present (no timing asserted)."""

import json

from vaisdc_mj.bench.benchmarks import TARGETS
from vaisdc_mj.cli import main


def test_bench_mpc_writes_a_complete_record(tmp_path, capsys):
    out = tmp_path / "mpc.json"
    assert main(["bench", "mpc", "--repeats", "1", "--out", str(out)]) == 0
    rec = json.loads(out.read_text())
    res = rec["results"]
    for key in ("osqp_mpc", "osqp_mpc_sparse", "osqp_mpc_public_api", "osqp_floor", "lqr",
                "scipy_mpc_finite_difference", "scipy_mpc_exact"):  # fmt: skip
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
