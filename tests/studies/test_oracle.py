"""The oracle: LQR on the plant's own full linearisation, checked against an independent DARE."""

import json

import numpy as np
import pytest
import scipy.linalg

from vaisdc_mj.cli import main
from vaisdc_mj.controllers import make_controller
from vaisdc_mj.controllers.base import Observation
from vaisdc_mj.controllers.lqr import PAPER_Q, PAPER_R
from vaisdc_mj.model.design import FullStateDesignModel
from vaisdc_mj.model.design_files import load_design_model, save_design_model
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.batch import simulate_batch
from vaisdc_mj.sim.plants import make_plant, plant_settings
from vaisdc_mj.sim.scenarios import ConstantForce, LinearForce, Scenario
from vaisdc_mj.sim.simulation import simulate
from vaisdc_mj.studies.designing.linearize import (
    closed_loop_radius,
    full_state_model,
    linearize_plant,
)

SETTINGS = plant_settings("mujoco", {"segments": 5})


@pytest.fixture(scope="module")
def chain():
    return make_plant("mujoco", SETTINGS)


@pytest.fixture(scope="module")
def oracle_model(chain):
    return full_state_model(chain, np.linspace(0.5, 3.0, 11))


def test_the_oracle_gain_is_the_dare_of_the_plant_linearisation(chain, oracle_model):
    # At a node, straight from scipy's DARE on an independent linearisation (its own call,
    # weights C' Q C): the table holds it to rounding.
    lqr = make_controller("lqr", oracle_model, 0.02)
    f = float(oracle_model.forces[4])
    lin = linearize_plant(chain, f, stepped=False)
    Q = lin.C.T @ np.diag(PAPER_Q) @ lin.C
    P = scipy.linalg.solve_discrete_are(lin.A, lin.B, Q, np.array([[PAPER_R]]))
    K = np.linalg.solve(PAPER_R + lin.B.T @ P @ lin.B, lin.B.T @ P @ lin.A)[0]
    K_exact = make_controller(
        "lqr",
        FullStateDesignModel(
            np.array([f]), lin.A[None], lin.B[:, 0][None], lin.x0[None], lin.C, 0.02, lin.states
        ),
        0.02,
    ).gain(f)
    np.testing.assert_allclose(K_exact, K, rtol=1e-9, atol=1e-9 * np.abs(K).max())
    # The scheduled table between its nodes: within interpolation error of the exact gain.
    np.testing.assert_allclose(lqr.gain(f), K, rtol=0, atol=2e-3 * np.abs(K).max())
    # And it stabilises the linearised chain, with the law on x - x0 as the controller runs it.
    assert closed_loop_radius(lin, lqr.gain(f)) < 1.0
    x = lin.x0 + 1e-3 * np.eye(len(lin.x0))[1]
    u, _ = lqr(Observation(t=0.0, z=np.zeros(4), f_measured=f, x=x))
    assert u == pytest.approx(-1e-3 * lqr.gain(f)[1], rel=1e-12)


def test_the_file_round_trip_and_the_bad_uses(tmp_path, oracle_model):
    path = save_design_model(oracle_model, tmp_path / "m.json")
    loaded = load_design_model(path)
    assert loaded.kind == "full-state" and loaded.states == oracle_model.states
    np.testing.assert_array_equal(loaded.Ad, oracle_model.Ad)
    np.testing.assert_array_equal(loaded.x0, oracle_model.x0)
    with pytest.raises(ConfigError, match="mpc needs a 4-state design model"):
        make_controller("mpc", loaded, 0.02)
    with pytest.raises(ConfigError, match="discrete=False needs a 4-state"):
        make_controller("lqr-continuous", loaded, 0.02)
    with pytest.raises(ConfigError, match="needs the plant's full state"):
        make_controller("lqr", loaded, 0.02)(Observation(t=0.0, z=np.zeros(4), f_measured=1.0))
    doc = json.loads(path.read_text())
    doc["C"] = doc["C"][:2]
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="shapes"):
        load_design_model(path)


def test_the_oracle_runs_the_same_one_at_a_time_and_batched(chain, oracle_model):
    scs = [
        Scenario(
            name="a", force=LinearForce(a=0.5, b=1.0), initial_state=(0, 0.1, 0, 0), duration=1.0
        ),
        Scenario(
            name="b",
            force=ConstantForce(value=2.0),
            initial_state=(0.01, -0.05, 0, 0),
            duration=1.0,
        ),
    ]
    single = [simulate(chain, make_controller("lqr", oracle_model, 0.02), sc) for sc in scs]
    batch = simulate_batch(SETTINGS, [make_controller("lqr", oracle_model, 0.02) for _ in scs], scs)
    for a, b in zip(single, batch, strict=True):
        assert a.completed and b.completed
        np.testing.assert_array_equal(a.z, b.z)
        np.testing.assert_array_equal(a.u, b.u)
    assert abs(single[0].z[-1, 1]) < abs(single[0].z[0, 1])  # it does steer the chord


def test_linearize_writes_the_oracle_model(tmp_path):
    out = tmp_path / "lin"
    args = [
        "linearize",
        "--segments",
        "3",
        "--forces",
        "0.5,2",
        "--grid",
        "5",
        "--save-model",
        "--controllers",
        "lqr",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    model = load_design_model(out / "full_state_model.json")
    assert model.n_states == len(model.states) and model.forces[0] == 0.5
    assert model.meta["plant"]["segments"] == 3


def test_the_doubling_dare_agrees_with_scipys_schur_solver(chain):
    # The fallback where scipy's Schur method fails (a 44-state chain's pencil): an
    # independent algorithm, checked against scipy where both work.
    from vaisdc_mj.controllers.riccati import dare_doubling

    for f in (1.0, 3.0):
        lin = linearize_plant(chain, f, stepped=False)
        Q, R = lin.C.T @ np.diag(PAPER_Q) @ lin.C, np.array([[PAPER_R]])
        P = scipy.linalg.solve_discrete_are(lin.A, lin.B, Q, R)
        np.testing.assert_allclose(
            dare_doubling(lin.A, lin.B, Q, R), P, rtol=0, atol=1e-9 * np.abs(P).max()
        )
