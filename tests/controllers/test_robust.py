"""The robust LQR over a model set: its cost against independent solutions, the band
between the members' buckling loads against beam theory, and the closed loop."""

import json
import math

import numpy as np
import pytest
from scipy.linalg import solve_discrete_lyapunov

from vaisdc_mj.cli import main
from vaisdc_mj.controllers import make_controller
from vaisdc_mj.controllers.robust import _cost, _lqr, robust_gain
from vaisdc_mj.model.design import PaperDesignModel, TabulatedDesignModel, model_set
from vaisdc_mj.model.design_files import load_design_model, save_design_model
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.model.params import ModelParams
from vaisdc_mj.sim.plants.mujoco_model import ChainSettings
from vaisdc_mj.sim.plants.mujoco_plant import MujocoPlant
from vaisdc_mj.sim.scenarios import ConstantForce, Scenario
from vaisdc_mj.sim.simulation import simulate

DT = 0.02
EI, L = 0.25, 0.5  # the MJCF's bending stiffness and tool length (models/soft_tool)


def test_the_worst_cost_is_the_lyapunov_solution_and_unstable_loops_are_refused():
    # The compiled cost against scipy's Lyapunov solver and eigenvalues, on random loops.
    rng = np.random.default_rng(0)
    stable = 0
    for _ in range(300):
        n = int(rng.choice([1, 2, 4]))
        A, B = 0.6 * rng.normal(size=(n, n)), rng.normal(size=(n, 1))
        K, Q, R = 0.3 * rng.normal(size=n), np.diag(rng.uniform(0.0, 2.0, n)), 0.1
        Acl = A - B @ K[None, :]
        cost, P = _cost(K, [(A, B)], Q, R)
        if np.abs(np.linalg.eigvals(Acl)).max() < 1:
            ref = solve_discrete_lyapunov(Acl.T, Q + R * np.outer(K, K))
            assert cost == pytest.approx(np.trace(ref), rel=1e-8)
            assert np.allclose(P, ref, rtol=1e-7, atol=1e-10)
            stable += 1
        else:
            assert cost == math.inf
    assert 50 < stable < 250  # both branches ran


def test_the_min_max_gain_of_scalar_models_is_the_closed_form_optimum():
    # x+ = 1.2 x + b u, b in {1, 3}: a gain holds both for k in (0.2, 0.733) only; the
    # nominal's LQR (b = 1, cheap input) does not hold b = 3. The cost of each loop is
    # (q + r k^2) / (1 - (a - b k)^2); the min-max over a fine grid of k is the optimum.
    a, q, r = 1.2, 1.0, 0.01
    mats = [(np.array([[a]]), np.array([[b]])) for b in (1.0, 3.0)]
    g = robust_gain(mats, np.eye(1) * q, r)
    assert g.stabilised and 0.2 < g.K[0] < 2.2 / 3
    ks = np.linspace(0.2001, 0.7332, 200001)
    worst = np.max([(q + r * ks**2) / (1 - (a - b * ks) ** 2) for b in (1.0, 3.0)], axis=0)
    assert g.K[0] == pytest.approx(ks[np.argmin(worst)], abs=2e-5)
    assert g.cost == pytest.approx(worst.min(), rel=1e-6)
    assert abs(a - 3.0 * _lqr(*mats[0], np.eye(1) * q, r)[0]) > 1  # (the nominal's gain)


def _paper_family():
    # The paper model's ZOH at three link masses, as identified-like tables.
    forces = np.geomspace(0.5, 8.0, 9)
    out = []
    for m in (0.04, 0.05, 0.06):
        Ad, Bd = PaperDesignModel(ModelParams(m=m)).discrete_batch(forces, DT)
        out.append(TabulatedDesignModel(forces, Ad, Bd, DT))
    return out


def test_a_model_set_is_refused_where_it_cannot_serve_and_round_trips(tmp_path):
    members = _paper_family()
    s = model_set(members, ("nominal", "m=0.04", "m=0.06"))
    back = load_design_model(save_design_model(s, tmp_path / "set.json"))
    assert back.kind == "model-set" and back.labels == s.labels
    assert all(np.array_equal(a.Ad, b.Ad) for a, b in zip(back.members, s.members, strict=True))
    with pytest.raises(ConfigError, match="designs on one model"):
        make_controller("mpc", back, DT)
    with pytest.raises(ConfigError, match="distinct labels"):
        model_set(members[:1], ("nominal",))
    with pytest.raises(ConfigError, match="was made for dt"):
        m = members[1]
        model_set((members[0], TabulatedDesignModel(m.forces, m.Ad, m.Bd, 0.01)), ("a", "b"))
    doc = json.loads((tmp_path / "set.json").read_text())
    doc["members"][1]["kind"] = "full-state"
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match=r"members\[1\] is a 'full-state' model"):
        load_design_model(tmp_path / "bad.json")


def test_the_robust_lqr_holds_every_member_of_a_paper_family_between_its_nodes():
    members = _paper_family()
    s = model_set(members, ("nominal", "m=0.04", "m=0.06"))
    c = make_controller("lqr", s, DT)
    assert c._table.stabilised.all() and not c._table.base_free.any()
    for f in np.geomspace(0.5, 8.0, 41):  # (between the table's nodes too)
        K = c.gain(f)
        for m in members:
            A, B = m.discrete(f, DT)
            assert np.abs(np.linalg.eigvals(A - B @ K[None, :])).max() < 1


@pytest.fixture(scope="module")
def vertex_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("vertices")
    args = [
        "identify",
        "--segments",
        "10",
        "--grid",
        "0",
        "--vertices",
        "bending_stiffness=0.2:0.3",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    return out


def test_the_band_lies_between_the_members_buckling_loads(vertex_run):
    # identify --vertices: the set of three chains; the nodes where no gain holds every
    # member lie between the softest and stiffest member's buckling loads, which beam
    # theory puts at pi^2 EI / (4 L^2) for a clamped column (the chain's is within 0.3%).
    model = load_design_model(vertex_run / "design_model.json")
    assert model.kind == "model-set" and len(model.members) == 3
    rep = json.loads((vertex_run / "robust.json").read_text())
    lo, hi = (math.pi**2 * ei / (4 * L**2) for ei in (0.2, 0.3))
    band = [n for n in rep["nodes"] if not n["stabilised"]]
    assert band and all(lo < n["force"] < hi for n in band)
    assert all(n["base_free"] for n in band)
    for n in rep["nodes"]:
        if n["stabilised"]:
            assert max(n["robust_radius"]) < 1
        else:  # the base's two integrators at 1, the bending stable on every member
            K = np.array(n["gain"])
            assert K[0] == 0 and K[2] == 0
            for m in model.members:
                A, B = m.discrete(n["force"], DT)
                r = np.sort(np.abs(np.linalg.eigvals(A - B @ K[None, :])))
                assert r[-2] == pytest.approx(1.0, abs=1e-6) and r[-3] < 1
    # Inside the band the nominal redesign leaves some member unstable at every node.
    assert all(max(n["nominal_radius"]) > 1 for n in band)


def test_inside_the_band_the_robust_gain_holds_the_bending_where_the_nominal_loses_it(
    vertex_run,
):
    # The soft vertex (EI 0.2) at a constant 2.25 N, past its own buckling load and below
    # the nominal's: the nominal redesign lets the tool fold; the robust gain holds it
    # (its base drifts: it has no position feedback there).
    model = load_design_model(vertex_run / "design_model.json")
    sc = Scenario(force=ConstantForce(2.25), initial_state=(0.0, 0.05, 0.0, 0.0), duration=6.0)
    plant = lambda: MujocoPlant(ChainSettings(segments=10, bending_stiffness=0.2))  # noqa: E731
    robust = simulate(plant(), make_controller("lqr", model, DT), sc)
    nominal = simulate(plant(), make_controller("lqr", model.members[0], DT), sc)
    assert np.max(np.abs(robust.z[-50:, 1])) < 0.01
    assert np.max(np.abs(nominal.z[-50:, 1])) > 0.3


def test_bad_vertices_are_one_line_errors_before_any_write(tmp_path, capsys):
    cases = [
        ("bending_stiffness=0.2:x", "is not a finite number"),
        ("stiffness=0.2", "unknown parameter"),
        ("bending_stiffness=-0.2", "bending_stiffness"),
        ("bending_stiffness=0.25", "every value is the nominal's"),
        ("", "names no parameter"),
    ]
    for k, (text, word) in enumerate(cases):
        out = tmp_path / f"o{k}"
        args = ["identify", "--segments", "10", "--vertices", text, "--out", str(out)]
        assert main(args) == 2
        err = capsys.readouterr().err.strip()
        assert word in err and len(err.splitlines()) == 1, err
        assert not out.exists()
    assert (
        main(
            [
                "identify",
                "--plant",
                "paper",
                "--vertices",
                "bending_stiffness=0.2",
                "--out",
                str(tmp_path / "p"),
            ]
        )
        == 2
    )
    assert "needs the mujoco plant" in capsys.readouterr().err


def test_a_command_refuses_a_set_for_a_controller_that_cannot_take_it_before_writing(
    tmp_path, capsys
):
    path = save_design_model(
        model_set(_paper_family(), ("nominal", "m=0.04", "m=0.06")), tmp_path / "set.json"
    )
    cases = {
        "compare": ["compare", "--controllers", "lqr,mpc", "--design-model", str(path)],
        "evaluate": [
            "evaluate",
            "--task",
            "soft_tool/runout_force",
            "--segments",
            "1",
            "--controllers",
            "pid",
            "--episodes",
            "2",
            "--design-model",
            str(path),
        ],
        "render": [
            "render",
            "--segments",
            "1",
            "--controllers",
            "mpc",
            "--design-model",
            str(path),
        ],
    }
    for name, args in cases.items():
        out = tmp_path / name / ("clip.mp4" if name == "render" else "o")
        assert main([*args, "--out", str(out)]) == 2, name
        err = capsys.readouterr().err.strip().splitlines()
        assert "designs on one model" in err[-1] and not (tmp_path / name).exists(), (name, err)
        assert not any(line.startswith("[vaisdc-mj]") for line in err), (name, err)
