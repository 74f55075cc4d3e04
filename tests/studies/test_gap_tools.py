"""Linearise, identify, redesign: each checked against physics computed another way."""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from vaisdc_mj.cli import main
from vaisdc_mj.controllers import make_controller
from vaisdc_mj.controllers.base import Observation
from vaisdc_mj.model.design import PaperDesignModel, TabulatedDesignModel
from vaisdc_mj.model.design_files import load_design_model, save_design_model
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.plants import make_plant, plant_settings
from vaisdc_mj.studies.designing.identify import IdentifySettings, identify
from vaisdc_mj.studies.designing.linearize import analyse, buckling_onset, linearize_plant

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from mdtables import table_problems  # noqa: E402


def _chain(**kw):
    return make_plant("mujoco", plant_settings("mujoco", kw))


@pytest.fixture(scope="module")
def clamped10():
    return _chain(segments=10)


def test_free_base_chain_linearises_to_the_paper_model():
    plant = _chain(segments=10, base="free")
    paper = PaperDesignModel(plant.design_params)
    for f in (1.0, 3.0):
        r = analyse(linearize_plant(plant, f), paper, {})
        lam = r["dominant_poles"][0][0]
        assert lam == pytest.approx(math.sqrt(paper.continuous(f)[0][3, 1]), rel=0.01)
        assert r["static_gain_theta_per_F"] == pytest.approx(
            r["paper"]["static_gain_theta_per_F"], rel=0.01
        )


@pytest.mark.parametrize("f", [1.0, 2.0])
def test_clamped_chain_static_lean_is_the_beam_columns(clamped10, f):
    """Base accelerating at F / (total mass): the tip's inertial load bends a beam-column."""
    EI, l, m_tip = 0.25, 0.5, 0.1
    total = 1.0 + m_tip + 0.001
    k = math.sqrt(f / EI)
    per_load = (math.tan(k * l) - k * l) / (k**3 * EI)  # tip deflection per lateral tip load
    beam = -per_load * m_tip / total / l  # chord angle per newton of base force
    r = analyse(linearize_plant(clamped10, f), PaperDesignModel(clamped10.design_params), {})
    assert r["static_gain_theta_per_F"] == pytest.approx(beam, rel=0.02)
    assert (
        r["paper"]["static_gain_theta_per_F"] > 0 > r["static_gain_theta_per_F"]
    )  # opposite signs


def test_buckling_onset_is_eulers_and_the_paper_lqr_is_unstable_below_it(clamped10):
    onset = buckling_onset(clamped10, 0.5, 5.0)
    assert onset == pytest.approx(math.pi**2 * 0.25 / (4 * 0.25), rel=0.02)
    lqr = make_controller("lqr", clamped10.design_model, 0.02)
    r = analyse(
        linearize_plant(clamped10, 1.0), PaperDesignModel(clamped10.design_params), {"lqr": lqr}
    )
    assert (
        r["closed_loop"]["lqr"]["mujoco_spectral_radius"]
        > 1.0
        > r["closed_loop"]["lqr"]["paper_spectral_radius"]
    )
    assert r["dominant_poles"][0][0] < 0  # self-stable below buckling


def test_identify_recovers_the_paper_model():
    model = identify(lambda: make_plant("paper"), IdentifySettings(forces=(1.0, 3.0)))
    paper = PaperDesignModel()
    for f in (1.0, 3.0):
        A, B = model.continuous(f)
        Ap, Bp = paper.continuous(f)
        for i, j in ((2, 1), (3, 1)):
            assert A[i, j] == pytest.approx(Ap[i, j], rel=0.01)
        np.testing.assert_allclose(B[2:, 0], Bp[2:, 0], rtol=0.01)


def test_identified_poles_match_the_linearisation(clamped10):
    model = identify(lambda: clamped10, IdentifySettings(forces=(1.0, 4.0)))
    for f in (1.0, 4.0):
        lin = analyse(linearize_plant(clamped10, f), PaperDesignModel(clamped10.design_params), {})
        ident = max(
            np.linalg.eigvals(model.continuous(f)[0]),
            key=lambda p: p.real if abs(p) > 1e-6 else -1e9,
        )
        lam = complex(*lin["dominant_poles"][0])  # (either of a conjugate pair)
        assert min(abs(ident - lam), abs(ident - lam.conjugate())) <= 0.05 * abs(lam)


def test_a_controller_designed_from_the_file_equals_one_from_memory(tmp_path):
    model = identify(
        lambda: make_plant("paper"), IdentifySettings(forces=(1.0, 2.0, 4.0), bursts=10)
    )
    path = save_design_model(model, tmp_path / "design_model.json")
    loaded = load_design_model(path)
    for name in ("lqr", "mpc"):
        a, b = make_controller(name, model, 0.02), make_controller(name, loaded, 0.02)
        obs = Observation(t=0.0, z=np.array([0.01, 0.05, 0.0, 0.1]), f_measured=2.5)
        assert a(obs)[0] == b(obs)[0]
    with pytest.raises(ConfigError, match="dt=0.02"):
        make_controller("lqr", loaded, 0.01)


@pytest.mark.parametrize(
    "edit, word",
    [
        (lambda d: d.update(version=99), "version 99"),
        (lambda d: d.update(Ad=d["Ad"][:1]), "shapes"),
        (lambda d: d["Bd"][0].__setitem__(1, float("nan")), "not finite"),
        (lambda d: d.update(format="x"), "not a vaisdc-mj-design-model file"),
    ],
)
def test_a_bad_design_model_file_is_a_one_line_error(tmp_path, capsys, edit, word):
    m = TabulatedDesignModel(np.array([1.0, 2.0]), np.stack([np.eye(4)] * 2), np.ones((2, 4)), 0.02)
    path = save_design_model(m, tmp_path / "m.json")
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc).replace("NaN", "NaN"))
    with pytest.raises(ConfigError, match=word):
        load_design_model(path)
    assert main(["compare", "--design-model", str(path), "--out", str(tmp_path / "o")]) == 2
    err = [x for x in capsys.readouterr().err.splitlines() if not x.startswith("[")]
    assert len(err) == 1 and word.split()[0] in err[0]


def test_gap_close_redesigns_and_closes_most_of_the_gap(tmp_path):
    out = tmp_path / "gap"
    args = [
        "gap",
        "--scenario",
        "runout",
        "--controllers",
        "lqr",
        "--segments",
        "5",
        "--base",
        "clamped",
        "--close",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    rows = json.loads((out / "gap.json").read_text())
    keys = {
        "controller",
        "variant",
        "design",
        "iae_paper_plant",
        "iae_mujoco",
        "contact_fraction",
        "stable",
        "gap_closed",
    }
    assert all(keys <= set(r) for r in rows)
    paper, ident = rows
    assert paper["design"] == "paper" and not paper["stable"]
    assert ident["design"] == "identified" and ident["stable"] and ident["contact_fraction"] == 1.0
    assert ident["gap_closed"] >= 0.9
    assert ident["variant"] == {"segments": 5, "base": "clamped", "tissue": "axial"}
    model = load_design_model(next((out / "models").glob("*.json")))
    assert model.meta["plant"]["segments"] == 5 and "versions" in model.meta
    # The oracle (LQR on the chain's full linearisation) is as good as the redesign or
    # better, far better than the paper design, and the redesign leaves little of it.
    oracle = ident["oracle"]
    assert oracle == paper["oracle"] and oracle["stable"] and oracle["closed_loop_spectral_radius"]
    assert oracle["iae"] <= 1.05 * ident["iae_mujoco"] and oracle["iae"] < 0.5 * paper["iae_mujoco"]
    assert (
        abs(ident["remaining_against_oracle"]) < 0.05 and paper["remaining_against_oracle"] is None
    )
    assert load_design_model(oracle["design_file"]).kind == "full-state"
    # J, the cost both designs minimise, beside the IAE: the same split, in J.
    assert all(r["cost_mujoco"] > 0 and r["cost_paper_plant"] > 0 for r in rows)
    assert oracle["cost"] < 0.5 * paper["cost_mujoco"]
    rem = (ident["cost_mujoco"] - oracle["cost"]) / (paper["cost_mujoco"] - oracle["cost"])
    assert ident["remaining_against_oracle_cost"] == pytest.approx(rem, rel=1e-12)
    md = (out / "gap.md").read_text()
    assert "the design model's" in md and "It minimises J" in md and "| J oracle |" in md
    # The tables it writes render (the closure's header once had an unescaped |eig|).
    assert not table_problems((out / "gap.md").read_text())
    assert (out / "gap.csv").is_file() and (out / "runs.parquet").is_file()


def test_the_design_model_is_selectable_everywhere(tmp_path, capsys):
    model = identify(lambda: _chain(segments=3), IdentifySettings(forces=(1.0, 3.0), bursts=10))
    path = str(save_design_model(model, tmp_path / "dm.json"))
    # Per controller in a config file, and for all of them on the command line.
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        f'[controllers]\nuse = ["lqr", "mpc"]\n[controllers.lqr]\ndesign_model = "{path}"\n'
    )
    out = tmp_path / "cmp"
    args = [
        "compare",
        "--config",
        str(cfg),
        "--plant",
        "mujoco",
        "--segments",
        "3",
        "--scenario",
        "runout",
        "--out",
        str(out),
        "--no-figures",
    ]
    assert main(args) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["config"]["designs"] == {"lqr": path}
    assert m["controllers"]["lqr"]["stable"] and not m["controllers"]["mpc"]["stable"]
    ev = tmp_path / "ev"
    assert (
        main(
            [
                "evaluate",
                "--task",
                "soft_tool/runout_force",
                "--controller",
                "lqr",
                "--base",
                "clamped",
                "--segments",
                "3",
                "--episodes",
                "2",
                "--time-limit",
                "1",
                "--design-model",
                path,
                "--out",
                str(ev),
            ]
        )
        == 0
    )
    assert (
        json.loads((ev / "evaluation.json").read_text())["controllers"]["lqr"]["design_file"]
        == path
    )
    gp = tmp_path / "gap"
    assert (
        main(
            [
                "gap",
                "--scenario",
                "runout",
                "--controllers",
                "lqr",
                "--segments",
                "3",
                "--design-model",
                path,
                "--out",
                str(gp),
            ]
        )
        == 0
    )
    assert "| lqr | N=3 |" in (gp / "gap.md").read_text()


def test_gap_takes_the_tissue_rung_as_a_variant_axis(tmp_path, capsys):
    out = tmp_path / "gap"
    args = [
        "gap",
        "--scenario",
        "runout",
        "--controllers",
        "lqr",
        "--segments",
        "5",
        "--tissue",
        "axial,fixed",
        "--close",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    rows = json.loads((out / "gap.json").read_text())
    assert sorted({r["variant"]["tissue"] for r in rows}) == ["axial", "fixed"]
    fixed = [r for r in rows if r["variant"]["tissue"] == "fixed"]
    assert [r["design"] for r in fixed] == ["paper", "identified"]
    assert "| lqr | N=5 fixed |" in (out / "gap.md").read_text()
    capsys.readouterr()
    bad = ["gap", "--segments", "5", "--tissue", "axial,jelly", "--out", str(tmp_path / "b")]
    assert main(bad) == 2
    err = [x for x in capsys.readouterr().err.splitlines() if not x.startswith("[")]
    assert len(err) == 1 and "'jelly'" in err[0] and not (tmp_path / "b").exists()


def test_the_transfer_matrix_crosses_every_design_with_every_plant(tmp_path, capsys):
    from vaisdc_mj.studies.analyses.gap import gap_runs, variant_label
    from vaisdc_mj.studies.analyses.transfer import transfer_markdown, transfer_runs

    # A transfer over a single MuJoCo variant is refused in one line, before any output.
    out = tmp_path / "t"
    args = [
        "gap",
        "--segments",
        "3",
        "--controllers",
        "lqr",
        "--close",
        "--transfer",
        "--out",
        str(out),
    ]
    assert main(args) == 2 and not out.exists()
    assert "--transfer needs at least two MuJoCo variants" in capsys.readouterr().err
    assert main(["gap", "--segments", "3", "--transfer", "--out", str(out)]) == 2
    # The matrix: every (design, plant, seed), each design file on every plant.
    runs = gap_runs("runout", ("lqr",), (3,), bases=("clamped", "free"))
    model = save_design_model(
        identify(lambda: make_plant("paper"), IdentifySettings(forces=(1.0, 2.0), bursts=5)),
        tmp_path / "m.json",
    )
    closed = [
        {**c, "design": {"kind": "identified", "file": str(model)}, "gap": False} for c in runs
    ]
    closed[1]["design"] = {"kind": "identified", "file": str(model)}
    matrix = transfer_runs(closed, (0, 1), variant_label)
    assert len(matrix) == 3 * 3 * 2  # designs (paper, clamped, free) x plants x seeds
    kinds = {json.dumps(c["plant"], sort_keys=True) for c in matrix}
    assert len(kinds) == 3 and any('"kind": "paper"' in k for k in kinds)
    assert sum("design" not in c for c in matrix) == 3 * 2  # the paper model on each plant
    # The robust row: the set of every plant's model (the paper model first), on each plant.
    from vaisdc_mj.studies.analyses.transfer import robust_set

    path = robust_set(closed, variant_label, tmp_path / "models" / "set.json")
    rset = load_design_model(path)
    assert rset.kind == "model-set" and rset.labels[0] == "paper plant" and len(rset.members) == 3
    with_robust = transfer_runs(closed, (0, 1), variant_label, str(path))
    extra = [c for c in with_robust if c.get("design", {}).get("kind") == "model-set"]
    assert len(with_robust) == len(matrix) + 3 * 2 and len(extra) == 3 * 2
    cell = {
        "controller": "lqr",
        "designed_on": "a",
        "plant": "a",
        "runs": 2,
        "failed": 0,
        "unstable": 1,
        "iae": {"iqm": 0.5, "iqm_ci95": [0.4, 0.6]},
        "iae_per_seed": [0.4, 0.6],
    }
    md = transfer_markdown(
        {"plants": ["a"], "seeds": [0, 1], "scenario": {"preset": "runout"}, "cells": [cell]}
    )
    assert "| a | 0.5 [0.4, 0.6]; 1 of 2 unstable | 0.5 | - |" in md
    cell["cost"] = {"iqm": 123.4, "iqm_ci95": [100.0, 150.0]}  # J beside the IAE
    md = transfer_markdown(
        {"plants": ["a"], "seeds": [0, 1], "scenario": {"preset": "runout"}, "cells": [cell]}
    )
    assert "| a | 0.5 [0.4, 0.6]; J 123; 1 of 2 unstable | 0.5 | - |" in md


def test_gap_bound_splits_every_row_in_three_parts(tmp_path, capsys):
    # --bound needs the closure, refused in one line before any output.
    bad = tmp_path / "bad"
    assert main(["gap", "--segments", "3", "--bound", "--out", str(bad)]) == 2
    err = [x for x in capsys.readouterr().err.splitlines() if not x.startswith("[")]
    assert len(err) == 1 and "--bound" in err[0] and not bad.exists()
    out = tmp_path / "gap"
    args = "gap --scenario runout --controllers lqr --segments 3 --base clamped --close --bound"
    args = [*args.split(), "--duration", "2.5", "--preview", "10,40,whole", "--out", str(out)]
    assert main(args) == 0
    rows = json.loads((out / "gap.json").read_text())
    b = rows[0]["bound"]
    assert all(r["bound"] == b for r in rows)
    mj, pp = b["mujoco"], b["paper_plant"]
    # Below every start (each row's own J among them, replayed bit for bit) and optimal
    # to the gradient's measure.
    starts = mj["starts"]
    assert set(starts) == {"lqr paper", "lqr identified", "oracle", "zero"}
    assert all(mj["cost"] <= s["start_cost"] for s in starts.values())
    assert starts["lqr paper"]["start_cost"] == rows[0]["cost_mujoco"]
    assert starts["lqr identified"]["start_cost"] == rows[1]["cost_mujoco"]
    assert starts["oracle"]["start_cost"] == rows[0]["oracle"]["cost"]
    assert mj["gradient"]["gradient_max"] < 1e-3 * mj["gradient"]["start_gradient_max"]
    assert mj["contact_fraction"] == 1.0 and mj["peak_u"] < mj["u_limit"]
    assert pp["starts"]["lqr paper"]["start_cost"] == rows[0]["cost_paper_plant"]
    assert pp["cost"] <= rows[0]["cost_paper_plant"]
    for r in rows:  # no row below its bound; three parts that sum
        assert r["above_bound"] is True
        sp = r["cost_split"]
        assert sp["design_model"] + sp["future"] + sp["plant"] == pytest.approx(
            sp["total"], rel=1e-12
        )
        assert sp["total"] == pytest.approx(r["cost_mujoco"] - pp["cost"], rel=1e-12)
    # The MPC that sees the force ahead: a controller the bound must also lie below (its
    # inputs were no start of the search), nearer to it the further it sees.
    prev = json.loads((out / "gap_preview.json").read_text())
    assert [p["horizon"] for p in prev] == [10, 40, 125] and prev[-1]["preview"] == "whole"
    assert all(p["bound"] == mj["cost"] and p["cost"] >= mj["cost"] for p in prev)
    assert prev[0]["cost"] > prev[1]["cost"] >= prev[2]["cost"]
    assert all(p["qp_failures"] == 0 and p["contact_kept"] for p in prev)
    md = (out / "gap.md").read_text()
    assert "| J bound MuJoCo |" in md and "not knowing the future" in md
    assert "What preview buys" in md
    assert not table_problems(md)
    # A second run reads the bounds from the gap database instead of searching again.
    import sqlite3

    con = sqlite3.connect(out / "gap.sqlite")
    assert con.execute("SELECT COUNT(*) FROM bounds").fetchone()[0] == 2
    con.close()
