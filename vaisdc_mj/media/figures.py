"""The paper's six chart types, controllers overlaid (matplotlib, PNG).

Angle convergence (Figs. 5, 11), control input (7, 13), end-effector position
(6, 12), phase plane (9, 15), integrated angle error (8, 14) and disturbance
rejection (10, 16).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from vaisdc_mj.model.dynamics import tip_position  # noqa: E402
from vaisdc_mj.model.params import ModelParams  # noqa: E402
from vaisdc_mj.sim.metrics import cumulative_integral  # noqa: E402
from vaisdc_mj.sim.simulation import Trajectory  # noqa: E402

__all__ = ["plot_comparison", "theta_scale", "FIGURES"]

FIGURES = ("angle", "input", "position", "phase", "integrated_error", "disturbance")


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    # Fixed metadata so that the same run gives the same bytes.
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)


def theta_scale(trajs: Mapping[str, Trajectory]) -> tuple[float, set[str]]:
    """``(limit, collapsed)``: the theta axis limit from the runs that stayed up, and the rest.

    A collapsed run (``|theta|`` reached its scenario's ``theta_fail``) would set the
    range and flatten every other curve; it is drawn to the edge and marked instead.
    ``limit`` is 0 when no run stayed up (then the axes scale to the data).
    """
    fail = {n: float(tr.scenario.get("theta_fail", np.pi / 2)) for n, tr in trajs.items()}
    collapsed = {n for n, tr in trajs.items() if np.any(np.abs(tr.z[:, 1]) >= fail[n])}
    upright = [tr for n, tr in trajs.items() if n not in collapsed]
    lim = 1.2 * max((float(np.max(np.abs(tr.z[:, 1]))) for tr in upright), default=0.0)
    return (max(lim, 1e-3) if upright else 0.0), collapsed


def _mark_exit(ax, t: np.ndarray, y: np.ndarray, lim: float, color) -> None:
    """An x where a curve leaves the axis at +-lim, with the time it left."""
    out = np.flatnonzero(np.abs(y) > lim)
    if lim > 0 and out.size:
        k = int(out[0])
        edge = float(np.sign(y[k]) * lim)
        ax.plot([t[k]], [edge], "x", color=color, ms=7, mew=2, clip_on=False)
        off = (4, -10 if edge > 0 else 4)
        ax.annotate(
            f"off scale from {t[k]:.2f} s",
            (t[k], edge),
            xytext=off,
            textcoords="offset points",
            fontsize=7,
            color=color,
        )


def plot_comparison(
    trajs: Mapping[str, Trajectory], out: Path, title: str, params: ModelParams
) -> list[Path]:
    """Write the six charts for ``trajs`` into ``out``; return their paths.

    Long: six matplotlib charts laid out one after the other; each is a few lines of
    plotting calls.
    """
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    names = list(trajs)
    # A collapsed run would flatten every other curve: scale to the runs that stayed up.
    th_lim, collapsed = theta_scale(trajs)
    upright = [trajs[n] for n in names if n not in collapsed]

    def each():
        for n in names:
            label = f"{n} (collapsed, off scale)" if n in collapsed and upright else n
            yield label, trajs[n]

    def clamp(ax, lim: float) -> None:
        if collapsed and upright and lim > 0:
            ax.set_ylim(-lim, lim)

    fig, ax = plt.subplots(figsize=(7, 3.6))
    for n, tr in each():
        (line,) = ax.plot(tr.t, tr.z[:, 1], label=n, lw=1.2)
        if n.endswith("off scale)"):
            _mark_exit(ax, tr.t, tr.z[:, 1], th_lim, line.get_color())
    ax.set(
        xlabel="time (s)",
        ylabel="deflection angle theta (rad)",
        title=f"Angle convergence: {title}",
    )
    clamp(ax, th_lim)
    ax.axhline(0, color="k", lw=0.5)
    ax.legend(fontsize=8)
    paths.append(out / "angle.png")
    _save(fig, paths[-1])

    fig, ax = plt.subplots(figsize=(7, 3.6))
    for n, tr in each():
        ax.step(tr.t[:-1], tr.u, where="post", label=n, lw=1.0)
    peak = max((float(np.max(np.abs(tr.u))) for _, tr in each() if tr.u.size), default=1.0)
    if peak > 50:
        ax.set_yscale("symlog", linthresh=10.0)
    ax.set(xlabel="time (s)", ylabel="input u (N)", title=f"Control input: {title}")
    ax.legend(fontsize=8)
    paths.append(out / "input.png")
    _save(fig, paths[-1])

    fig, ax = plt.subplots(figsize=(7, 3.6))
    for n, tr in each():
        if n.endswith("off scale)"):
            continue
        (line,) = ax.plot(tr.t, tip_position(params, tr.z)[:, 0], label=f"{n} tip", lw=1.2)
        ax.plot(tr.t, tr.z[:, 0], ls="--", color=line.get_color(), lw=0.8, label=f"{n} base")
    ax.set(xlabel="time (s)", ylabel="position x (m)", title=f"End-effector position: {title}")
    ax.legend(fontsize=7, ncol=2)
    paths.append(out / "position.png")
    _save(fig, paths[-1])

    fig, ax = plt.subplots(figsize=(5, 4.5))
    for n, tr in each():
        ax.plot(tr.z[:, 1], tr.z[:, 3], label=n, lw=1.0)
        ax.plot(tr.z[0, 1], tr.z[0, 3], "o", color=ax.lines[-1].get_color(), ms=4)
    ax.set(xlabel="theta (rad)", ylabel="theta dot (rad/s)", title=f"Phase plane: {title}")
    if collapsed and upright:
        ax.set_xlim(-th_lim, th_lim)
        w = 1.2 * max(float(np.max(np.abs(tr.z[:, 3]))) for tr in upright)
        ax.set_ylim(-w, w)
    ax.legend(fontsize=8)
    paths.append(out / "phase.png")
    _save(fig, paths[-1])

    fig, ax = plt.subplots(figsize=(7, 3.6))
    for n, tr in each():
        ax.plot(tr.t, cumulative_integral(tr.t, tr.z[:, 1]), label=n, lw=1.2)
    ie = [float(np.max(np.abs(cumulative_integral(tr.t, tr.z[:, 1])))) for tr in upright]
    clamp(ax, 1.2 * max(ie, default=0.0))
    ax.set(
        xlabel="time (s)", ylabel="int theta dt (rad s)", title=f"Integrated angle error: {title}"
    )
    ax.legend(fontsize=8)
    paths.append(out / "integrated_error.png")
    _save(fig, paths[-1])

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 4.8), sharex=True, height_ratios=(1, 2))
    first = trajs[names[0]]
    a1.plot(first.t, first.f, color="k", lw=1.2)
    a1.set(ylabel="tissue force f (N)", title=f"Disturbance rejection: {title}")
    for n, tr in each():
        (line,) = a2.plot(tr.t, tr.z[:, 1], label=n, lw=1.0)
        if n.endswith("off scale)"):
            _mark_exit(a2, tr.t, tr.z[:, 1], th_lim, line.get_color())
    a2.set(xlabel="time (s)", ylabel="theta (rad)")
    clamp(a2, th_lim)
    a2.legend(fontsize=8)
    paths.append(out / "disturbance.png")
    _save(fig, paths[-1])
    return paths
