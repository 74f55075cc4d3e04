import numpy as np
import pytest

from vaisdc_mj.sim.metrics import compute_metrics, cumulative_integral, settling_time
from vaisdc_mj.sim.simulation import Trajectory


def _traj(theta, u=None, x=None, dt=0.1, termination="completed"):
    n = len(theta) - 1
    t = dt * np.arange(n + 1)
    z = np.zeros((n + 1, 4))
    z[:, 1] = theta
    if x is not None:
        z[:, 0] = x
        z[:, 2] = np.gradient(x, dt)
    u = np.zeros(n) if u is None else np.asarray(u, dtype=float)
    return Trajectory(
        t=t,
        z=z,
        f=np.ones(n + 1),
        f_measured=np.ones(n),
        u=u,
        iterations=np.full(n, 5),
        status=np.array(["solved"] * n),
        fallback=np.array([""] * n),
        solve_time=np.zeros(n),
        step_time=np.zeros(n),
        termination=termination,
        controller="test",
        scenario={"theta_fail": 1.5},
        dt=dt,
    )


def test_settling_time_absolute_band():
    t = np.arange(6.0)
    assert settling_time(t, np.array([0.5, 0.2, 0.005, 0.02, 0.001, 0.0]), 0.01) == 4.0
    assert settling_time(t, np.array([0.005] * 6), 0.01) == 0.0
    assert settling_time(t, np.array([0.5, 0.2, 0.1, 0.0, 0.0, 0.02]), 0.01) is None


def test_overshoot_and_integrals():
    theta = np.array([0.2, 0.1, -0.05, 0.0, 0.0])
    m = compute_metrics(_traj(theta))
    assert m["overshoot"] == pytest.approx(0.05)
    assert m["overshoot_pct"] == pytest.approx(25.0)
    assert m["iae"] == pytest.approx(0.1 * (0.15 + 0.075 + 0.025 + 0.0))
    assert m["ise"] == pytest.approx(np.trapezoid(theta**2, dx=0.1))
    assert m["max_abs_theta"] == pytest.approx(0.2)


def test_input_metrics():
    u = np.array([10.0, -10.0, 2.0, 2.0])
    m = compute_metrics(_traj(np.zeros(5), u=u, dt=0.5))
    assert m["energy"] == pytest.approx((100 + 100 + 4 + 4) * 0.5)
    assert m["input_tv"] == pytest.approx(20 + 12 + 0)
    assert m["peak_u"] == 10.0
    assert m["saturated_fraction"] == 0.5


def test_work_uses_base_velocity():
    x = np.linspace(0, 1.0, 11)  # 1 m/s
    m = compute_metrics(_traj(np.zeros(11), u=np.full(10, 2.0), x=x, dt=0.1))
    assert m["work"] == pytest.approx(2.0 * 1.0, rel=1e-9)


def test_unsettled_and_collapsed_runs():
    theta = np.linspace(0.1, 1.6, 11)
    m = compute_metrics(_traj(theta))
    assert m["settling_time"] is None and m["collapsed"] and not m["stable"]
    m2 = compute_metrics(_traj(np.zeros(11), termination="diverged"))
    assert m2["settling_time"] is None and not m2["stable"] and not m2["completed"]


def test_stable_needs_the_final_window_inside_the_band():
    theta = np.zeros(31)
    theta[-3] = 0.06
    assert not compute_metrics(_traj(theta))["stable"]
    theta[-3] = 0.04
    assert compute_metrics(_traj(theta))["stable"]


def test_cumulative_integral():
    t = np.linspace(0, 1, 101)
    np.testing.assert_allclose(cumulative_integral(t, 2 * t)[-1], 1.0, rtol=1e-12)


def test_the_cost_is_the_lqrs_quadratic_cost_over_the_periods():
    # J = sum_k z_k' Q z_k + R u_k^2 with the paper's weights (Q = diag(100, 1, 1000, 1),
    # R = 0.1), k over the periods: the last sample (the end state) is not a period's.
    from vaisdc_mj.controllers.lqr import PAPER_Q, PAPER_R
    from vaisdc_mj.sim.metrics import MetricSettings

    theta = np.array([0.2, 0.1, -0.05, 0.0, 9.0])  # the 9 is the end state: no cost
    x = np.array([0.0, 0.01, 0.03, 0.02, 0.0])
    u = np.array([1.0, -2.0, 0.5, 0.0])
    tr = _traj(theta, u=u, x=x)
    by_hand = 0.0
    for k in range(4):
        z = tr.z[k]
        by_hand += sum(q * v * v for q, v in zip(PAPER_Q, z, strict=True)) + PAPER_R * u[k] ** 2
    assert compute_metrics(tr)["cost"] == pytest.approx(by_hand, rel=1e-12)
    # Other weights, a full matrix: theta alone, and R = 1.
    Q = np.zeros((4, 4))
    Q[1, 1] = 1.0
    own = compute_metrics(tr, MetricSettings(cost_Q=tuple(Q.ravel()), cost_R=1.0))["cost"]
    assert own == pytest.approx(np.sum(theta[:4] ** 2) + np.sum(u**2), rel=1e-12)
    with pytest.raises(Exception, match="cost_Q has 3 entries"):
        MetricSettings(cost_Q=(1.0, 2.0, 3.0))
