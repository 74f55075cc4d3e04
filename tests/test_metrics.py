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
        t=t, z=z, f=np.ones(n + 1), f_measured=np.ones(n), u=u,
        iterations=np.full(n, 5), status=np.array(["solved"] * n), fallback=np.array([""] * n),
        solve_time=np.zeros(n), step_time=np.zeros(n), termination=termination,
        controller="test", scenario={"theta_fail": 1.5}, dt=dt,
    )  # fmt: skip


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
