"""The clairvoyant bound (`vaisdc_mj.studies.designing.bound`) against problems solved another way.

The convex case exactly (bounded least squares over the inputs of an affine model, box
inactive and active), the paper ODE against the finite-horizon LQ solution of its
linearisation with the force known, MuJoCo's chained ``mjd_transitionFD`` against the
linearisation's own central differences of the plant's stepping, and on the chain: a
row's inputs replayed reproduce its cost, and the bound ends below it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vaisdc_mj.controllers import make_controller
from vaisdc_mj.model.design import PaperDesignModel
from vaisdc_mj.model.params import ModelParams
from vaisdc_mj.sim.metrics import MetricSettings, compute_metrics, cost_weights
from vaisdc_mj.sim.plants import PaperPlant, PaperPlantSettings, make_plant, table_settings
from vaisdc_mj.sim.plants.contract import PlantState
from vaisdc_mj.sim.scenarios import ConstantForce, get_scenario
from vaisdc_mj.sim.simulation import simulate
from vaisdc_mj.studies.designing.bound import BoundSettings, clairvoyant, linear_optimum, rollout
from vaisdc_mj.studies.designing.linearize import linearize_plant

Q, R = cost_weights(MetricSettings())


class AffinePlant:
    """``x+ = A_k x + B_k u``, ``z = x``: the paper model's maps at the scenario's forces."""

    def __init__(self, sc, params: ModelParams) -> None:
        dm = PaperDesignModel(params)
        f = sc.force.values(np.arange(sc.n_steps) * sc.dt)
        self.A, self.B = dm.discrete_batch(f, sc.dt)
        self.x0 = np.array(sc.initial_state, dtype=float)

    def reset(self, sc) -> PlantState:
        self.k, self.x = 0, self.x0.copy()
        return PlantState(t=0.0, z=self.x.copy(), f_measured=0.0, f_true=0.0)

    def step(self, u: float) -> PlantState:
        self.x = self.A[self.k] @ self.x + self.B[self.k] * u
        self.k += 1
        return PlantState(t=0.0, z=self.x.copy(), f_measured=0.0, f_true=0.0)

    def snapshot(self):
        return self.k, self.x.copy()

    def restore(self, snap) -> None:
        self.k, self.x = snap[0], snap[1].copy()

    def period_jacobian(self, u: float):
        return self.A[self.k], self.B[self.k]

    def design_jacobian(self):
        return np.eye(4)

    def exact(self, u_limit: float) -> tuple[float, np.ndarray]:
        n = self.A.shape[0]
        return linear_optimum(
            self.A,
            self.B,
            np.zeros((n, 4)),
            np.broadcast_to(np.eye(4), (n, 4, 4)),
            np.zeros((n, 4)),
            self.x0,
            Q,
            R,
            u_limit,
        )


def _short(name: str, duration: float, **kw):
    return dataclasses.replace(get_scenario(name), duration=duration, **kw)


@pytest.mark.parametrize("share", [None, 0.5])
def test_convex_case_reaches_the_exact_optimum(share):
    # Box inactive (None), and at half the unbounded optimum's peak input (active).
    sc = _short("runout", 2.5)  # across the buckling load (1 -> 3 N at 2 s)
    plant = AffinePlant(sc, ModelParams())
    _, u_free = plant.exact(1e6)
    limit = 1e6 if share is None else share * float(np.max(np.abs(u_free)))
    j_exact, u_exact = plant.exact(limit)
    b = clairvoyant(plant, sc, {"zero": np.zeros(sc.n_steps)}, Q, R, BoundSettings(u_limit=limit))
    assert b.cost == pytest.approx(j_exact, rel=1e-9)
    assert np.max(np.abs(b.u - u_exact)) < 1e-5 * np.max(np.abs(u_exact))
    active = np.abs(u_exact) >= limit - 1e-9
    assert active.any() == (share is not None)
    assert b.peak_u <= limit


def test_paper_plant_against_the_finite_horizon_lq_solution():
    # f held over each period (substeps = 1), a small start: the ODE is its linearisation
    # to second order, the LQ solution with f known is the bound where the box is inactive.
    sc = _short("runout", 4.0, initial_state=(0.0, 0.002, 0.0, 0.0))
    params = ModelParams()
    plant = PaperPlant(params, PaperPlantSettings(force_sampling="substep", substeps=1))
    j_lq, u_lq = AffinePlant(sc, params).exact(10.0)
    # (from the LQR's inputs: open loop from zero the tool buckles away at 3 N)
    tr = simulate(plant, make_controller("lqr", plant.design_model, sc.dt), sc)
    b = clairvoyant(plant, sc, {"lqr": tr.u}, Q, R)
    assert b.cost == pytest.approx(j_lq, rel=1e-4)
    assert np.max(np.abs(b.u - u_lq)) < 1e-3 * np.max(np.abs(u_lq))
    assert b.gradient["gradient_max"] < 1e-3 * b.gradient["start_gradient_max"]


def test_mujoco_period_jacobian_against_the_linearisation():
    # Chained forward differences per physics step (mjd_transitionFD) against central
    # differences of whole periods of the plant's own stepping (`linearize_plant`).
    f = 1.5
    plant = make_plant("mujoco", table_settings({"kind": "mujoco", "segments": 3}))
    lin = linearize_plant(plant, f, 0.02)
    sc = dataclasses.replace(
        get_scenario("linear"),
        force=ConstantForce(value=f),
        initial_state=(0.0, 0.0, 0.0, 0.0),
        duration=0.1,
    )
    plant.reset(sc)
    A, B = plant.period_jacobian(0.0)
    assert np.max(np.abs(A - lin.A)) < 1e-4 * np.max(np.abs(lin.A))
    assert np.max(np.abs(B - lin.B[:, 0])) < 1e-4 * np.max(np.abs(lin.B))
    assert np.max(np.abs(plant.design_jacobian() - lin.C)) < 1e-6


def test_mujoco_bound_from_a_row_ends_below_it():
    sc = get_scenario("runout", seed=3)
    sc = dataclasses.replace(sc, duration=1.0)
    plant = make_plant("mujoco", table_settings({"kind": "mujoco", "segments": 3}))
    tr = simulate(plant, make_controller("lqr", plant.design_model, sc.dt), sc)
    row_cost = compute_metrics(tr)["cost"]
    replay = rollout(plant, sc, tr.u, Q, R, 10.0)
    assert replay.cost == row_cost  # the plant replays the row bit for bit
    assert np.array_equal(replay.z, tr.z)
    b = clairvoyant(
        plant, sc, {"lqr": tr.u, "zero": np.zeros(sc.n_steps)}, Q, R, BoundSettings(iterations=8)
    )
    assert b.cost < row_cost and b.cost <= b.starts["zero"]["start_cost"]
    assert b.starts["lqr"]["start_cost"] == row_cost
    assert b.gradient["gradient_max"] < 1e-2 * b.gradient["start_gradient_max"]
    # the bound's inputs replayed give its cost (an input sequence the plant runs)
    assert rollout(plant, sc, b.u, Q, R, 10.0).cost == b.cost
    assert b.contact_fraction == 1.0
