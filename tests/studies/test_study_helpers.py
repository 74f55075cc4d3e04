"""Direct tests of study modules the command line reaches: claims, gap preview and bound,
the robust study's vertices, the identify request and the report's metrics table.

Each is called here with inputs whose answer is known by hand, so a wrong sign, a lost
row or a check that lets a bad value through fails without running a whole command.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.studies.analyses.claims import (
    BASELINES,
    CLAIMS,
    check_audit_inputs,
    claims_markdown,
    evaluate_claims,
)
from vaisdc_mj.studies.analyses.gap_bound import bound_markdown, cost_split, group_key
from vaisdc_mj.studies.analyses.gap_preview import WHOLE, parse_horizons, preview_markdown
from vaisdc_mj.studies.designing.identification import identify_request
from vaisdc_mj.studies.designing.identify import IdentifySettings
from vaisdc_mj.studies.designing.robust_study import parse_vertices, vertex_settings
from vaisdc_mj.studies.report import metrics_table


def _metrics(settling: float | None, iae: float, energy: float, tv: float) -> dict:
    return {
        "settling_time": settling,
        "iae": iae,
        "energy": energy,
        "input_tv": tv,
        "duration": 10.0,
    }


def _claims_rows() -> list[dict]:
    ctrls = {
        "mpc": _metrics(2.0, 0.2, 1.0, 3.0),
        "pid": _metrics(None, 1.0, 12.0, 3.0),  # never settled within the 10 s run
        "pid-literal": _metrics(8.0, 0.5, 4.0, 6.0),
    }
    return evaluate_claims({"linear": {"controllers": ctrls}})


def test_claims_are_judged_against_each_baseline_by_hand():
    rows = _claims_rows()
    assert len(rows) == len(CLAIMS) * len(BASELINES)
    got = {(r["claim"], r["baseline"]): r for r in rows}
    # IAE: 1 - 0.2 / 1.0 = 0.8 >= 0.75 holds; 1 - 0.2 / 0.5 = 0.6 does not.
    assert got["deformation_error", "pid"]["measured"] == pytest.approx(0.8)
    assert got["deformation_error", "pid"]["verdict"] == "holds"
    assert got["deformation_error", "pid-literal"]["verdict"] == "does not hold"
    # PID never settled: the reduction is at least 1 - 2 / 10, a lower bound that holds.
    conv = got["convergence", "pid"]
    assert conv["bound"] == "lower" and conv["measured"] == pytest.approx(0.8)
    assert conv["verdict"] == "holds"
    assert got["convergence", "pid-literal"]["measured"] == pytest.approx(0.75)
    # Energy: 1 / 12 <= 1 / 6 holds; 1 / 4 does not.
    assert got["energy", "pid"]["verdict"] == "holds"
    assert got["energy", "pid-literal"]["verdict"] == "does not hold"
    # Smoothness is strict: an equal input variation is not smoother.
    assert got["smoothness", "pid"]["verdict"] == "does not hold"
    assert got["smoothness", "pid-literal"]["measured"] == pytest.approx(0.5)


def test_claims_table_marks_a_lower_bound_and_a_missing_value():
    md = claims_markdown(_claims_rows())
    assert md.count("\n") == 2 + len(CLAIMS) * len(BASELINES)
    assert "| convergence | linear | pid | 50.0% | >= 80.0% | 2 | n/a | holds |" in md


def test_audit_inputs_refuse_vae_parts_without_the_vae():
    with pytest.raises(ConfigError, match="--data and --mlp serve the VAE-MPC rows"):
        check_audit_inputs(None, Path("d.npz"), Path("m.pt"))
    check_audit_inputs(None, None, None)  # nothing asked: nothing to read


def test_preview_horizons_parse_and_refuse():
    assert parse_horizons("10, 50,whole") == (10, 50, WHOLE)
    for bad, why in (("0", "horizons >= 1"), ("ten", "horizons >= 1"), ("10,10", "twice")):
        with pytest.raises(ConfigError, match=why):
            parse_horizons(bad)


def test_preview_table_has_a_row_per_horizon_and_names_a_failure():
    v = {"segments": 10, "base": "clamped", "tissue": "axial"}
    rows = [
        {
            "variant": v,
            "horizon": 20,
            "preview": 20,
            "formulation": "condensed",
            "iae": 0.5,
            "cost": 2.0,
            "held": {"mpc": {"cost": 3.0}},
            "oracle": {"cost": 1.5},
            "bound": 1.0,
            "qp_failures": 0,
            "contact_kept": True,
        },
        {
            "variant": v,
            "horizon": 500,
            "preview": WHOLE,
            "formulation": "sparse",
            "error": "QP failed",
        },
    ]
    md = preview_markdown(rows, "linear")
    body = [ln for ln in md.splitlines() if ln.startswith("| 10 ")]
    assert body[0] == "| 10 | clamped | axial | 20 | condensed | 0.5 | 2 | 3 | 1.5 | 1 | 0 | kept |"
    assert "500 (whole run)" in body[1] and "failed: QP failed" in body[1]


def _bound(cost: float, paper: float, contact: float | None = 1.0) -> dict:
    grad = {"start_gradient_max": 1.0, "gradient_max": 1e-3}
    side = {"start": "zero", "gradient": grad, "last_changes": [1e-6], "peak_u": 2.0, "wall_s": 1.0}
    return {
        "mujoco": {**side, "cost": cost, "contact_fraction": contact},
        "paper_plant": {**side, "cost": paper},
    }


def test_cost_split_parts_sum_to_the_row_less_the_paper_bound():
    row = {"cost_mujoco": 5.0, "oracle": {"cost": 3.0, "contact_kept": True}}
    sp = cost_split(row, _bound(2.0, 1.5))
    assert sp == {"design_model": 2.0, "future": 1.0, "plant": 0.5, "total": 3.5}
    assert sum(sp[k] for k in ("design_model", "future", "plant")) == sp["total"]
    assert cost_split(row, _bound(2.0, 1.5, contact=0.9)) is None  # a bound off the tissue
    assert cost_split({"cost_mujoco": 5.0, "oracle": {}}, _bound(2.0, 1.5)) is None


def test_bound_rows_group_by_variant_and_the_table_shows_the_split():
    a = {"plant": {"kind": "mujoco", "segments": 10}, "scenario": {"name": "linear"}, "seed": 1}
    assert group_key(a) == group_key({**a, "controller": "mpc"})
    assert group_key(a) != group_key({**a, "seed": 2})
    assert bound_markdown([{"variant": {}, "bound": None}]) == []
    v = {"segments": 10, "base": "clamped", "tissue": "axial"}
    b = _bound(2.0, 1.5)
    row = {
        "variant": v,
        "bound": b,
        "controller": "lqr",
        "design": "paper",
        "cost_mujoco": 5.0,
        "cost_split": {"design_model": 2.0, "future": 1.0, "plant": 0.5, "total": 3.5},
    }
    lines = bound_markdown([row])
    assert "| lqr | N = 10 clamped axial | paper | 5 | +2 | +1 | +0.5 | 3.5 |" in lines
    assert sum(ln.startswith("| N = 10 clamped axial | 2 |") for ln in lines) == 1


def test_vertices_parse_and_refuse():
    got = parse_vertices("bending_stiffness=0.2:0.3, damping_ratio=0.1")
    assert got == {"bending_stiffness": (0.2, 0.3), "damping_ratio": (0.1,)}
    for bad, why in (
        ("length=0.2", "unknown parameter 'length'"),
        ("bending_stiffness=0.2,bending_stiffness=0.3", "twice"),
        ("bending_stiffness=0.2:nan", "not a finite number"),
        ("bending_stiffness=0.2:0.2", "twice"),
        ("bending_stiffness=", "expected name=value"),
        (" , ", "names no parameter"),
    ):
        with pytest.raises(ConfigError, match=why):
            parse_vertices(bad)


def test_vertex_members_leave_out_the_nominal_value():
    from vaisdc_mj.sim.plants.mujoco_model import ChainSettings, build_model

    s = ChainSettings(segments=2)
    ei = build_model(s).values["bending_stiffness"]  # the MJCF's own value
    members = vertex_settings(s, {"bending_stiffness": (ei, 2 * ei)})
    assert [label for label, _ in members] == ["nominal", f"bending_stiffness={2 * ei:g}"]
    assert members[1][1].bending_stiffness == 2 * ei
    with pytest.raises(ConfigError, match="every value is the nominal's"):
        vertex_settings(s, {"bending_stiffness": (ei,)})


def test_identify_request_refuses_vertices_off_the_chain():
    from vaisdc_mj.sim.plants import plant_settings

    ident = IdentifySettings()
    paper = plant_settings("paper", {})
    with pytest.raises(ConfigError, match="--vertices needs the mujoco plant"):
        identify_request("paper", paper, {"kind": "paper"}, ident, vertices="damping_ratio=0.1")
    chain = plant_settings("mujoco", {"segments": 2})
    with pytest.raises(ConfigError, match="a set of 4-state models"):
        identify_request(
            "mujoco", chain, {"kind": "mujoco"}, ident, order="5", vertices="damping_ratio=0.1"
        )
    req = identify_request("mujoco", chain, {"kind": "mujoco"}, ident)
    assert str(req.order) == "4" and req.members is None


def test_metrics_table_writes_never_yes_and_four_digits():
    m = {"settling_time": None, "iae": 0.123456, "stable": True, "saturated_fraction": 0.0}
    md = metrics_table({"controllers": {"lqr": m}})
    row = md.splitlines()[2]
    assert row.startswith("| lqr | never | 0.1235 | ")
    assert row.endswith("| 0 | yes |")
