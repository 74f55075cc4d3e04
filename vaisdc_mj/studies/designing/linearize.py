"""Linearising the MuJoCo plant about its straight, preloaded equilibrium.

Per tissue force ``f``, by central finite differences of MuJoCo's own dynamics
(with the integrator the plant runs; no ``mjd_transitionFD``, which refuses RK4):

* the continuous model ``x' = Ac x + Bc u`` of the full state
  ``x = [q, v]`` (slider, every hinge, the tissue slide; the tissue's lateral
  track is prescribed by the base and is not a state), from ``qacc``;
* the discrete map over one control period ``x+ = A x + B u`` (input held, the
  force held per physics step: exactly what `MujocoPlant.step` does);
* ``C``: the design state ``z = [x, theta, xdot, thetadot] = C x`` (theta the
  chord angle, linearised).

From them `analyse` gives the dominant poles, the static lean per base force
``d theta / d F``, the zeros of ``F -> x``, and the closed-loop eigenvalues of
each memoryless controller's linear law (probed at the force) on the plant,
beside the paper model's values at the same force.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
import scipy.linalg

from vaisdc_mj.model.design import FullStateDesignModel, PaperDesignModel
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.plants.chain import OneChain, chord, set_design_state, set_tissue_force
from vaisdc_mj.sim.plants.mujoco_plant import MujocoPlant, state_indices
from vaisdc_mj.sim.scenarios import ConstantForce, ForceBatch
from vaisdc_mj.sim.sensors import CURVATURE

__all__ = [
    "Linearization",
    "linearize_plant",
    "analyse",
    "linearize_markdown",
    "controller_gain",
    "controllability_margin",
    "band",
    "band_markdown",
    "closed_loop_radius",
    "loop_status",
    "UNREACHABLE",
    "force_grid",
    "model_band",
    "NEUTRAL",
    "full_state_model",
    "OBSERVER_SETS",
    "observability_margin",
    "observability_report",
    "observability_markdown",
    "full_state_rows",
    "affine_family",
]

#: Central-difference step: 1e-6 showed spurious fast modes in MuJoCo probes, 1e-5 did not.
EPS = 1e-5


@dataclass(frozen=True)
class Linearization:
    """The plant linearised at one force.

    Attributes:
        force: Tissue force (N).
        dt: Control period of the discrete map (s).
        A: Discrete state map over one control period (nx, nx).
        B: Discrete input map (nx, 1), per newton of base force.
        Ac: Continuous state matrix (nx, nx).
        Bc: Continuous input matrix (nx, 1).
        C: Design-state map (4, nx).
        states: Names of the entries of ``x``.
        x0: The equilibrium ``x`` (straight tool, tissue preloaded by ``force``) about
            which the maps hold: they act on ``x - x0``.
    """

    force: float
    dt: float
    A: np.ndarray
    B: np.ndarray
    Ac: np.ndarray
    Bc: np.ndarray
    C: np.ndarray
    states: tuple[str, ...]
    x0: np.ndarray


def linearize_plant(
    plant: MujocoPlant, f: float, dt: float = 0.02, *, stepped: bool = True
) -> Linearization:
    """Linearise ``plant`` at the straight tool preloaded by tissue force ``f`` (N).

    ``stepped``: the discrete map from differences of the plant's own stepping (the
    default, exact to the integrator); False: the zero-order hold of the continuous
    model over ``dt`` (about 25x cheaper, for fine force grids: `band`).

    Long: the load, rate, step and Jacobian closures share the plant's state at the
    equilibrium; split, they would carry it between functions.
    """
    m, d, lay = plant.model, plant.data, plant.layout
    ts = float(m.opt.timestep)
    nsub = round(dt / ts)
    if nsub < 1 or abs(nsub * ts - dt) > 1e-9 * dt:
        raise ConfigError(f"dt={dt!r} is not a multiple of the MuJoCo timestep {ts!r}")
    qi, vi, names = state_indices(plant.model, lay)
    n = len(qi)
    forces = ForceBatch([ConstantForce(value=float(f))])
    rows = OneChain(m, d, lay)
    mujoco.mj_resetData(m, d)
    set_design_state(lay, m, d, (0.0, 0.0, 0.0, 0.0), float(f))
    q0, v0 = d.qpos.copy(), d.qvel.copy()
    x0 = np.concatenate([q0[qi], v0[vi]])

    def load(x: np.ndarray, u: float) -> None:
        d.qpos[:], d.qvel[:] = q0, v0
        d.qpos[qi], d.qvel[vi] = x[:n], x[n:]
        d.act[:] = 0.0
        d.ctrl[lay.motor] = u / lay.gear
        d.time = 0.0

    def advance(x: np.ndarray, u: float) -> np.ndarray:
        load(x, u)
        rows.advance(None, forces, nsub)
        return np.concatenate([d.qpos[qi], d.qvel[vi]])

    def rate(x: np.ndarray, u: float) -> np.ndarray:
        load(x, u)
        set_tissue_force(lay, d, float(f))  # (the elastic rung's anchor at rest for f)
        mujoco.mj_forward(m, d)
        out = np.concatenate([d.qvel[qi], d.qacc[vi]])
        d.xfrc_applied[lay.tip, 2] = 0.0
        return out

    def jac(fun, at_u: float) -> tuple[np.ndarray, np.ndarray]:
        J = np.zeros((2 * n, 2 * n))
        for i in range(2 * n):
            e = np.zeros(2 * n)
            e[i] = EPS
            J[:, i] = (fun(x0 + e, at_u) - fun(x0 - e, at_u)) / (2 * EPS)
        du = 1e-3  # newtons: the map is affine in u to rounding
        Bj = ((fun(x0, du) - fun(x0, -du)) / (2 * du))[:, None]
        return J, Bj

    Ac, Bc = jac(rate, 0.0)
    if stepped:
        A, B = jac(advance, 0.0)
    else:
        aug = np.zeros((2 * n + 1, 2 * n + 1))
        aug[: 2 * n, : 2 * n], aug[: 2 * n, 2 * n :] = Ac * dt, Bc * dt
        E = scipy.linalg.expm(aug)
        A, B = E[: 2 * n, : 2 * n], E[: 2 * n, 2 * n :]
    # C: x and xdot are entries of the state; theta and thetadot from the chord.
    C = np.zeros((4, 2 * n))
    s_q = int(np.flatnonzero(qi == lay.slider_q)[0])
    s_v = n + int(np.flatnonzero(vi == lay.slider_v)[0])
    C[0, s_q], C[2, s_v] = 1.0, 1.0
    for i in range(n):
        e = np.zeros(2 * n)
        e[i] = EPS
        load(x0 + e, 0.0)
        mujoco.mj_kinematics(m, d)
        tp = chord(lay, d)[0]
        load(x0 - e, 0.0)
        mujoco.mj_kinematics(m, d)
        tm = chord(lay, d)[0]
        C[1, i] = C[3, n + i] = (tp - tm) / (2 * EPS)
    load(x0, 0.0)
    mujoco.mj_forward(m, d)
    return Linearization(float(f), float(dt), A, B, Ac, Bc, C, tuple(names), x0)


#: `affine_family`'s test: the linearisation at interior forces against the line through
#: the ends, relative to its largest entry.
AFFINE_TOL = 1e-9


def affine_family(
    plant: MujocoPlant, lo: float, hi: float, dt: float = 0.02
) -> Callable[[float], Linearization] | None:
    """The continuous linearisation over ``[lo, hi]`` as a line in ``f``, where it is one.

    On the axial rung the tissue force enters the chain's linear dynamics linearly (the
    same straight tool, an axial load; measured: 5e-14 off a line at N = 10); on the
    fixed rung it does not (1e-3: the contact's friction cone moves with the load).
    Checked here at a third and at two thirds of the range (`AFFINE_TOL`); where it
    holds, the returned function gives the linearisation at any force of the range from
    the two ends (the zero-order hold of the interpolated ``Ac``, ``Bc``; ``x0`` and
    ``C`` interpolated too), as `linearize_plant` with ``stepped=False`` would to that
    tolerance. None where it does not hold.
    """
    if not hi > lo:
        return None
    ends = [linearize_plant(plant, f, dt, stepped=False) for f in (lo, hi)]

    def at(f: float) -> Linearization:
        w = (float(f) - lo) / (hi - lo)
        a, b = ends

        def mix(x: np.ndarray, y: np.ndarray) -> np.ndarray:
            return (1.0 - w) * x + w * y

        Ac, Bc = mix(a.Ac, b.Ac), mix(a.Bc, b.Bc)
        n = Ac.shape[0]
        aug = np.zeros((n + 1, n + 1))
        aug[:n, :n], aug[:n, n:] = Ac * dt, Bc * dt
        E = scipy.linalg.expm(aug)
        return Linearization(
            float(f),
            float(dt),
            E[:n, :n],
            E[:n, n:],
            Ac,
            Bc,
            mix(a.C, b.C),
            a.states,
            mix(a.x0, b.x0),
        )

    at = functools.lru_cache(maxsize=4096)(at)  # (every controller row asks the same forces)
    for w in (1.0 / 3.0, 2.0 / 3.0):
        f = lo + w * (hi - lo)
        direct, line = linearize_plant(plant, f, dt, stepped=False), at(f)
        for name in ("Ac", "Bc", "x0", "C"):
            x, y = getattr(direct, name), getattr(line, name)
            if np.abs(x - y).max() > AFFINE_TOL * max(np.abs(x).max(), 1e-300):
                return None
    return at


def full_state_model(
    plant: MujocoPlant,
    forces: Sequence[float],
    dt: float = 0.02,
    meta: dict[str, Any] | None = None,
) -> FullStateDesignModel:
    """The plant's full linearisation at each force as a design model: the oracle's.

    Each node is `linearize_plant` with ``stepped=False`` (the zero-order hold of the
    continuous model: its closed-loop radii are within about 1e-5 of the stepped
    map's, at 1/25 of the cost); between nodes the model interpolates linearly, so
    give a grid that holds the buckling load (`force_grid`).

    Example:
        >>> from vaisdc_mj.sim.plants import make_plant
        >>> m = full_state_model(make_plant("mujoco"), [1.0, 2.0])
        >>> m.n_states == len(m.states), m.C.shape[0]
        (True, 4)
    """
    fs = np.unique(np.asarray(forces, dtype=float))
    if fs.size < 1 or not np.all(fs > 0):
        raise ConfigError(f"forces {list(forces)!r}: expected forces > 0 N")
    lins = [linearize_plant(plant, float(f), dt, stepped=False) for f in fs]
    rows = [full_state_rows(L, plant) for L in lins]
    lo, hi = plant.input_limits
    return FullStateDesignModel(
        forces=fs,
        Ad=np.array([L.A for L in lins]),
        Bd=np.array([L.B[:, 0] for L in lins]),
        x0=np.array([L.x0 for L in lins]),
        C=lins[0].C,  # (the chord's gradient at the straight tool: the same at every force)
        dt=float(dt),
        states=lins[0].states,
        u_min=float(lo),
        u_max=float(hi),
        meta=dict(meta or {}),
        outputs={
            n: np.array([r[n] for r in rows]) for n in rows[0] if n not in ("encoder", "chord")
        },
    )


def controller_gain(controller: Any, f: float, delta: float = 1e-3) -> np.ndarray | None:
    """The linear law ``u = -K z`` of a memoryless controller near ``z = 0`` at force ``f``.

    Probed by central differences on unit states (bounds inactive); None for a
    controller whose output depends on its history (PID), whose gain is not static.
    A full-state controller (the oracle) gives its gain on the full state.
    """
    if getattr(controller, "full_state", False):
        return np.asarray(controller.gain(float(f)), dtype=float)
    from vaisdc_mj.controllers.base import Observation

    K = np.zeros(4)
    for i in range(4):
        vals = []
        for s in (1.0, -1.0):
            z = np.zeros(4)
            z[i] = s * delta
            controller.reset()
            u, _ = controller(Observation(t=0.0, z=z, f_measured=float(f)))
            vals.append(u)
        K[i] = -(vals[0] - vals[1]) / (2 * delta)
    controller.reset()
    u1, _ = controller(Observation(t=0.0, z=np.array([delta, 0, 0, 0]), f_measured=float(f)))
    u2, _ = controller(Observation(t=0.0, z=np.array([delta, 0, 0, 0]), f_measured=float(f)))
    controller.reset()
    # A solver's warm start moves the answer by its tolerance; a PID's memory by far more.
    return None if abs(u1 - u2) > 1e-3 * max(abs(u1), 1e-6) else K


def _dominant(poles: np.ndarray, k: int = 4) -> list[list[float]]:
    p = poles[np.abs(poles) > 1e-6]  # the base's free double integrator sits at 0
    p = p[np.argsort(-p.real)][:k]
    return [[float(v.real), float(v.imag)] for v in p]


def _zeros(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Transmission zeros of ``(A, B, C, 0)``: finite eigenvalues of Rosenbrock's pencil."""
    n = A.shape[0]
    M = np.block([[A, B], [C, np.zeros((1, 1))]])
    N = np.zeros_like(M)
    N[:n, :n] = np.eye(n)
    w = scipy.linalg.eigvals(M, N)
    return w[np.isfinite(w) & (np.abs(w) < 1e8)]


def _static_gain(Ac: np.ndarray, Bc: np.ndarray, C: np.ndarray, keep: np.ndarray) -> float | None:
    """``d theta / d F`` at rest: the chain's subsystem without the free base x, xdot."""
    As, Bs, Cs = Ac[np.ix_(keep, keep)], Bc[keep], C[1, keep]
    try:
        return float(-Cs @ np.linalg.solve(As, Bs)[:, 0])
    except np.linalg.LinAlgError:
        return None


def analyse(
    lin: Linearization, design: PaperDesignModel, controllers: dict[str, Any]
) -> dict[str, Any]:
    """Poles, static gain, zeros and closed-loop eigenvalues at the force, beside the paper's."""
    f, dt = lin.force, lin.dt
    n2 = lin.A.shape[0]
    base = [i for i, s in enumerate(lin.states) if s in ("slider", "slider_dot")]
    keep = np.array([i for i in range(n2) if i not in base])
    poles = np.linalg.eigvals(lin.Ac)
    zeros = _zeros(lin.Ac, lin.Bc, lin.C[0:1])
    Ap, Bp = design.continuous(f)
    pz = _zeros(Ap, Bp, np.array([[1.0, 0, 0, 0]]))
    paper_gain = float(-(Ap[3, 1] ** -1) * Bp[3, 0]) if Ap[3, 1] != 0 else None
    Ad, Bd = design.discrete(f, dt)
    closed: dict[str, Any] = {}
    for name, ctrl in controllers.items():
        K = controller_gain(ctrl, f)
        if K is None:
            closed[name] = None
            continue
        lam = np.linalg.eigvals(_closed_map(lin, K))
        lam_p = None if K.size != 4 else np.linalg.eigvals(Ad - Bd @ K[None, :])  # (full state)
        closed[name] = {
            "K": K.tolist(),
            "mujoco_spectral_radius": float(np.max(np.abs(lam))),
            "paper_spectral_radius": None if lam_p is None else float(np.max(np.abs(lam_p))),
            "mujoco_dominant": [float(abs(v)) for v in lam[np.argsort(-np.abs(lam))][:3]],
        }
    real_max = max((p[0] for p in _dominant(poles, 50)), default=0.0)
    return {
        "force": f,
        "dominant_poles": _dominant(poles),
        "unstable": bool(real_max > 1e-6),
        "static_gain_theta_per_F": _static_gain(lin.Ac, lin.Bc, lin.C, keep),
        "zeros_F_to_x": sorted(
            ([float(z.real), float(z.imag)] for z in zeros), key=lambda v: abs(complex(*v))
        )[:4],
        "paper": {
            "dominant_poles": _dominant(np.linalg.eigvals(Ap)),
            "static_gain_theta_per_F": paper_gain,
            "zeros_F_to_x": sorted(
                ([float(z.real), float(z.imag)] for z in pz[np.isfinite(pz)]),
                key=lambda v: abs(complex(*v)),
            ),
        },
        "closed_loop": closed,
    }


def controllability_margin(A: np.ndarray, B: np.ndarray, k: int = 4) -> float:
    """The Popov-Belevitch-Hautus margin of ``(A, B)`` at its ``k`` slowest modes.

    ``min over those eigenvalues lam of sigma_min([lam I - A, B])`` for a discrete map
    (the slowest: nearest 1): zero exactly when one of those modes cannot be moved by
    the input, as at the buckling load, where the base's drift and the buckling mode
    coincide at 1 and one base force cannot steer both. In the state's own units (SI,
    ``B`` per newton); compare it across forces, not across models.

    Example:
        >>> import numpy as np
        >>> A = np.diag([1.0, 1.0]); B = np.array([[1.0], [1.0]])  # two equal modes
        >>> controllability_margin(A, B, k=2) < 1e-12
        True
    """
    lam = np.linalg.eigvals(A)
    slow = lam[np.argsort(np.abs(lam - 1.0))][: min(k, len(lam))]
    n = A.shape[0]
    return float(
        min(
            np.linalg.svd(np.hstack([v * np.eye(n) - A, B.astype(complex)]), compute_uv=False)[-1]
            for v in slow
        )
    )


#: The sensor sets of an observability report, smallest first.
OBSERVER_SETS: tuple[tuple[str, ...], ...] = (
    ("encoder",),
    ("chord",),
    ("base-moment",),
    ("encoder", "chord"),
    ("encoder", "base-moment"),
    ("chord", "base-moment"),
    ("encoder", "chord", "base-moment"),
    ("encoder", "curvature-1"),
    ("encoder", *CURVATURE),
)
#: A set whose margin is below this fraction of the report's largest is unobservable.
UNOBSERVABLE = 1e-9


def observability_margin(A: np.ndarray, H: np.ndarray, k: int = 4) -> float:
    """The PBH margin of ``(A, H)`` at its ``k`` slowest modes: `controllability_margin`'s dual.

    Zero exactly when one of those modes leaves no trace in ``H x`` (the chord alone
    never sees the base position). In the rows' units (SI); it saturates at the scale
    of ``lam I - A`` when ``H`` is large, so compare it across forces, not sets.
    """
    return controllability_margin(A.T, H.T, k)


def modal_visibility(A: np.ndarray, H: np.ndarray, k: int = 4) -> float:
    """``min ||H v||`` over the unit eigenvectors ``v`` of the ``k`` slowest modes of ``A``.

    How much the least visible slow mode shows in the readings per unit of its
    amplitude; with ``H``'s rows divided by each sensor's noise, in units of noise.
    """
    lam, V = np.linalg.eig(A)
    slow = np.argsort(np.abs(lam - 1.0))[: min(k, len(lam))]
    return float(min(np.linalg.norm(H @ (V[:, i] / np.linalg.norm(V[:, i]))) for i in slow))


def full_state_rows(lin: Linearization, plant: MujocoPlant) -> dict[str, np.ndarray]:
    """The sensors' output rows on a full linearisation's state ``x - x0``.

    ``encoder`` and ``chord``: the design-state map's rows; ``base-moment``: the base
    hinge's spring and damping ``k1 q1 + b1 q1dot`` (the sensor less the armature's
    inertia, which is 1e-4 of it at N = 10: it depends on the input through ``qacc``);
    ``curvature-J``: its tendon's coefficients on the gauge's hinge angles.
    """
    m, lay = plant.model, plant.layout
    rows = {"encoder": lin.C[0], "chord": lin.C[1]}
    name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, int(m.dof_jntid[lay.hinge_v[0]]))
    if lay.base_moment >= 0 and name in lin.states:
        row = np.zeros(len(lin.states))
        row[lin.states.index(name)] = float(m.jnt_stiffness[m.dof_jntid[lay.hinge_v[0]]])
        row[lin.states.index(f"{name}_dot")] = float(m.dof_damping[lay.hinge_v[0]])
        rows["base-moment"] = row
    # A curvature station: its fixed tendon's sum of hinge angles over the gauge (exact).
    for j, adr in enumerate(lay.curvature):
        if adr < 0:
            continue
        t = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, f"curvature_{j + 1}")
        row = np.zeros(len(lin.states))
        for w in range(int(m.tendon_adr[t]), int(m.tendon_adr[t] + m.tendon_num[t])):
            joint = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, int(m.wrap_objid[w]))
            if joint in lin.states:
                row[lin.states.index(joint)] = float(m.wrap_prm[w])
        rows[f"curvature-{j + 1}"] = row
    return rows


def observability_report(
    maps: Sequence[tuple[float, np.ndarray, dict[str, np.ndarray]]],
) -> dict[str, Any]:
    """Per sensor set (`OBSERVER_SETS`) and force, the observability margin.

    Args:
        maps: ``(force, A, rows)`` per force: the discrete state map and each sensor's
            output row (a sensor without a row is left out of every set).

    Returns:
        ``{"forces", "noise", "sets": {set: [PBH margin per force]}, "visibility": {set:
        [least modal visibility per force]}, "unobservable": {set: [forces]}}``: the
        margin on the rows in SI, the visibility on the rows divided by each sensor's
        default noise (`controllers.kalman.SENSOR_STD`), comparable across sets.
    """
    from vaisdc_mj.controllers.kalman import SENSOR_STD

    forces = [float(f) for f, _, _ in maps]
    have = set.intersection(*(set(r) for _, _, r in maps)) if maps else set()
    sets: dict[str, list[float]] = {}
    seen: dict[str, list[float]] = {}
    for combo in OBSERVER_SETS:
        if not set(combo) <= have:
            continue
        key = ", ".join(combo)
        sets[key] = [
            observability_margin(A, np.array([rows[s] for s in combo])) for _, A, rows in maps
        ]
        seen[key] = [
            modal_visibility(A, np.array([rows[s] / SENSOR_STD[s] for s in combo]))
            for _, A, rows in maps
        ]
    top = max((max(v) for v in sets.values()), default=0.0)
    bad = {
        k: [f for f, g in zip(forces, v, strict=True) if g < UNOBSERVABLE * top]
        for k, v in sets.items()
    }
    return {
        "forces": forces,
        "noise": {s: SENSOR_STD[s] for s in sorted(have)},
        "sets": sets,
        "visibility": seen,
        "unobservable": {k: v for k, v in bad.items() if v},
    }


def observability_markdown(rep: dict[str, Any], title: str) -> str:
    """Per sensor set: its least margin and where, its largest, and any unobservable force."""
    lines = [
        f"### Observability per sensor set: {title}",
        "",
        "The 4 slowest modes: the PBH margin (rows in SI) and the least visible mode's "
        "trace in the readings per unit amplitude, in units of each sensor's noise "
        f"({', '.join(f'{k} {v:g}' for k, v in rep['noise'].items())}).",
        "",
        "| sensors | PBH margin, least (force) | least visibility (force) | unobservable at |",
        "|---|---|---|---|",
    ]
    f = rep["forces"]
    for k, v in rep["sets"].items():
        i = int(np.argmin(v))
        vis = rep["visibility"][k]
        j = int(np.argmin(vis))
        bad = rep["unobservable"].get(k)
        where = ", ".join(f"{x:g} N" for x in bad) if bad else "-"
        lines.append(f"| {k} | {v[i]:.3g} ({f[i]:g} N) | {vis[j]:.3g} ({f[j]:g} N) | {where} |")
    return "\n".join(lines) + "\n"


#: A closed-loop radius within this of 1 is neutral, not unstable: a stuck tip's lateral
#: position has an eigenvalue at 1 (friction keeps no position), which the finite
#: differences place within about 1e-6 of it.
NEUTRAL = 1e-5


def _closed_map(lin: Linearization, K: np.ndarray) -> np.ndarray:
    # u = -K z (z = C x), or u = -K x for a full-state gain (the oracle's).
    if K.size == lin.A.shape[0]:
        return lin.A - lin.B @ K[None, :]
    return lin.A - lin.B @ K[None, :] @ lin.C


def closed_loop_radius(lin: Linearization, K: np.ndarray) -> float:
    """Spectral radius of the law ``u = -K z`` (``z = C x``) on the linearised plant.

    A gain with one entry per state of ``lin`` is a full-state law ``u = -K x``.
    """
    return float(np.max(np.abs(np.linalg.eigvals(_closed_map(lin, K)))))


#: A closed-loop eigenvalue ``lam`` is a mode no input reaches when the PBH test's
#: ``sigma_min([lam I - A, B])`` is below this fraction of ``|[I - A, B]|``: 3e-11 to 1e-9
#: at the clamped N = 10 chain's buckling load and at every force of the fixed rung's
#: stuck tip, 1e-4 or more for the chain's other slow modes.
UNREACHABLE = 1e-6


def loop_status(lin: Linearization, K: np.ndarray) -> tuple[float, str]:
    """The closed loop's spectral radius and ``"stable"``, ``"marginal"`` or ``"unstable"``.

    Unstable: the radius exceeds 1 by more than `NEUTRAL`. Marginal: the radius is 1
    within `NEUTRAL` at a mode no input reaches (`UNREACHABLE`): a mode that neither
    decays nor grows whatever the gain, as the buckling mode at the buckling load and a
    stuck tip's position on friction (the loop holds it where it is). Else stable, a
    controllable mode within `NEUTRAL` of 1 included (the finite differences' reach).

    Example:
        >>> import numpy as np
        >>> A, B = np.diag([1.0, 0.5]), np.array([[0.0], [1.0]])  # the first mode unreached
        >>> lin = Linearization(1.0, 0.02, A, B, A - np.eye(2), B, np.eye(2), ("a", "b"), np.zeros(2))
        >>> loop_status(lin, np.zeros(2)), loop_status(lin, np.array([0.0, 0.4]))[1]
        ((1.0, 'marginal'), 'marginal')
    """
    lam = np.linalg.eigvals(_closed_map(lin, K))
    radius = float(np.max(np.abs(lam)))
    if radius > 1.0 + NEUTRAL:
        return radius, "unstable"
    n = lin.A.shape[0]
    scale = float(np.linalg.norm(np.hstack([np.eye(n) - lin.A, lin.B]), 2))
    for v in lam[np.abs(np.abs(lam) - 1.0) <= NEUTRAL]:
        pencil = np.hstack([v * np.eye(n) - lin.A, lin.B.astype(complex)])
        pbh = np.linalg.svd(pencil, compute_uv=False)[-1]
        if pbh <= UNREACHABLE * scale:
            return radius, "marginal"
    return radius, "stable"


def force_grid(plant: MujocoPlant, lo: float, hi: float, n: int) -> tuple[np.ndarray, float | None]:
    """``n`` forces evenly over ``[lo, hi]`` plus the buckling load there, and that load.

    The load (`buckling_onset`, None when the straight tool does not turn unstable in the
    range) joins the grid so that a band narrower than its spacing is not stepped over.
    """
    forces = np.linspace(lo, hi, n)
    onset = buckling_onset(plant, lo, hi) if hi > lo else None
    return (np.sort(np.append(forces, onset)) if onset is not None else forces), onset


def band(
    plant: MujocoPlant,
    lo: float,
    hi: float,
    *,
    n: int = 200,
    gains: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The plant per force on a fine grid: controllability margin and closed-loop radii.

    ``n`` forces evenly over ``[lo, hi]``, plus the buckling load there (bisection:
    `buckling_onset`), each linearised (the continuous model's hold over the period:
    ``stepped=False``); per force the margin of the full model
    (`controllability_margin`) and, for each memoryless controller of ``gains`` (name:
    controller), the spectral radius of its linear law on the plant.

    Returns:
        ``{"forces", "margin", "spectral_radius": {name: [...]}, "buckling_onset",
        "unstable_forces": {name: [forces with radius > 1 + NEUTRAL]}}``.
    """
    forces, onset = force_grid(plant, lo, hi, n)
    margin: list[float] = []
    radius: dict[str, list[float | None]] = {k: [] for k in (gains or {})}
    status: dict[str, list[str | None]] = {k: [] for k in (gains or {})}
    for f in forces:
        lin = linearize_plant(plant, float(f), stepped=False)
        margin.append(controllability_margin(lin.A, lin.B))
        for name, ctrl in (gains or {}).items():
            K = controller_gain(ctrl, float(f))
            r, st = (None, None) if K is None else loop_status(lin, K)
            radius[name].append(r)
            status[name].append(st)

    def where(kind: str) -> dict[str, list[float]]:
        return {
            k: [float(f) for f, s in zip(forces, v, strict=True) if s == kind]
            for k, v in status.items()
        }

    return {
        "forces": forces.tolist(),
        "margin": margin,
        "buckling_onset": onset,
        "spectral_radius": radius,
        "unstable_forces": where("unstable"),
        "marginal_forces": where("marginal"),
    }


def model_band(model: Any, n: int = 200) -> dict[str, Any]:
    """A tabulated design model's controllability margin on a fine grid over its nodes.

    ``n`` forces evenly from the first node to the last, the nodes among them: the
    model as a controller sees it, interpolated between the nodes.
    """
    fs = np.asarray(model.forces, dtype=float)
    forces = np.unique(np.concatenate([np.linspace(fs[0], fs[-1], n), fs]))
    Ad, Bd = model.discrete_batch(forces, model.dt)
    margin = [controllability_margin(a, b[:, None]) for a, b in zip(Ad, Bd, strict=True)]
    i = int(np.argmin(margin))
    return {
        "forces": forces.tolist(),
        "margin": margin,
        "least": {
            "force": float(forces[i]),
            "margin": float(margin[i]),
            "below_largest": float(max(margin) / margin[i]),
        },
    }


def band_markdown(b: dict[str, Any], title: str) -> str:
    """The fine grid in a few lines: the margin's dip and each controller's unstable forces."""
    f, mg = np.asarray(b["forces"]), np.asarray(b["margin"])
    i = int(np.argmin(mg))
    onset = b["buckling_onset"]
    lines = [
        f"### The buckling band: {title}",
        "",
        f"{len(f)} forces from {f[0]:g} to {f[-1]:g} N"
        + (f", the buckling load {onset:.4g} N among them" if onset is not None else "")
        + f". Controllability margin (PBH, slowest 4 modes): {mg.max():.3g} at most, "
        f"{mg[i]:.3g} at its least, at {f[i]:.4g} N "
        f"({mg.max() / mg[i]:.3g}x below the largest).",
        "",
    ]
    for name, bad in b["unstable_forces"].items():
        marg = b.get("marginal_forces", {}).get(name) or []
        tail = (
            f"; marginal (radius 1 at a mode no input reaches) at {len(marg)}, "
            f"{min(marg):.4g} to {max(marg):.4g} N"
            if marg
            else ""
        )
        if not bad:
            lines.append(
                f"- {name}: closed-loop spectral radius at most 1 (+{NEUTRAL:g}) at "
                f"every force{tail}."
            )
        else:
            lines.append(
                f"- {name}: unstable (radius > 1 + {NEUTRAL:g}) at {len(bad)} of {len(f)} forces, "
                f"{min(bad):.4g} to {max(bad):.4g} N{tail}."
            )
    return "\n".join(lines) + "\n"


def held_base(lin: Linearization) -> np.ndarray:
    """The continuous state matrix with the base held: the states but the slider's.

    The base force that keeps the slider's acceleration 0 (``u = -Ac[v] x / Bc[v]``,
    ``v`` its velocity's row) holds it where it starts, as a weld would; the slider's
    position and velocity then stay 0 and are dropped.
    """
    n = lin.Ac.shape[0]
    if lin.states[0] != "slider":
        raise ValueError(f"the first state is {lin.states[0]!r}, not the base slider")
    v = n // 2  # (positions first, then velocities: the slider's velocity)
    b = lin.Bc[:, 0]
    held = lin.Ac - np.outer(b, lin.Ac[v]) / b[v]
    keep = [i for i in range(n) if i not in (0, v)]
    return held[np.ix_(keep, keep)]


#: A growth rate (1/s) above which an instability is felt within a run: doubling in 7 s.
FELT_RATE = 0.1


def buckling_onset(
    plant: MujocoPlant,
    lo: float,
    hi: float,
    iterations: int = 30,
    *,
    held: bool = False,
    rate: float = 1e-6,
) -> float | None:
    """The force in ``[lo, hi]`` at which the straight tool turns unstable (bisection), or None.

    ``held``: with the base held (`held_base`); otherwise the base slider is free (no
    base force, the open loop), as a controller that does nothing leaves it. ``rate``:
    the growth rate (1/s) a mode must pass to count (the default: any growth; on the
    fixed rung a held base creeps from about 2.5 N at rates below 2e-3 1/s, friction
    holding the tip by its damping, and buckles near 20 N: `FELT_RATE` tells them apart).
    """

    def unstable(f: float) -> bool:
        lin = linearize_plant(plant, f, stepped=False)  # (Ac alone decides)
        p = np.linalg.eigvals(held_base(lin) if held else lin.Ac)
        p = p[np.abs(p) > 1e-6]
        return bool(p.real.max() > rate)

    if unstable(lo) or not unstable(hi):
        return None
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
    return 0.5 * (lo + hi)


#: The forces up to which the held base's onsets are sought (N): above the fixed rung's
#: held-base buckling (about 20 N at the default tool).
ONSET_RANGE = 40.0


def held_onsets(plant: MujocoPlant, hi: float) -> dict[str, float | None]:
    """The straight tool's onsets with the base held, up to ``hi`` (N).

    ``any``: the first growth at all; ``felt``: the first growth faster than
    `FELT_RATE` (doubling within 7 s). On the fixed rung they differ: friction holds the
    tip by its damping, so the tool creeps from about 2.5 N and buckles near 20 N.
    """
    return {
        "any": buckling_onset(plant, 0.05, hi, held=True),
        "felt": buckling_onset(plant, 0.05, hi, held=True, rate=FELT_RATE),
        "felt_rate": FELT_RATE,
        "searched_to": float(hi),
    }


def _onset_lines(onset: float | None, held: dict[str, Any] | None) -> list[str]:
    def at(v: float | None) -> str:
        return "none in the range" if v is None else f"{v:.4g} N"

    lines = [
        f"Instability onset of the straight tool, the base slider free (no base force, "
        f"the open loop): {at(onset)}"
    ]
    if held is not None:
        rate = held["felt_rate"]
        felt = f"; growing faster than {rate:g}/s (doubling within {math.log(2) / rate:.2g} s) "
        same = (
            held["any"] is not None
            and held["felt"] is not None
            and (held["felt"] - held["any"] <= 0.01 * held["any"])
        )
        law = " (the elastic tissue's law ends there)" if held.get("law_limited") else ""
        lines.append(
            "Instability onset with the base held (the slider kept still, as a weld "
            f"would, up to {held['searched_to']:g} N{law}): {at(held['any'])}"
            + ("" if same else f"{felt}from {at(held['felt'])}")
        )
    return lines


def linearize_markdown(
    rows: Sequence[dict[str, Any]],
    title: str,
    onset: float | None,
    held: dict[str, Any] | None = None,
) -> str:
    """The analysis as Markdown (one row per force, then the closed loops).

    ``onset``: the straight tool's onset with the base slider free; ``held``: with the
    base held (`held_onsets`).
    """

    def poles(ps):
        return ", ".join(f"{a:+.3g}{b:+.3g}j" if abs(b) > 1e-9 else f"{a:+.3g}" for a, b in ps[:2])

    def num(v):
        return "n/a" if v is None else f"{v:+.4g}"

    lines = [
        f"### Linearisation: {title}",
        "",
        *[x for line in _onset_lines(onset, held) for x in (line, "")],
        "| f (N) | dominant poles MuJoCo (1/s) | paper | d theta / d F MuJoCo (rad/N) | paper | slowest zeros F -> x MuJoCo | paper |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        p = r["paper"]
        lines.append(
            f"| {r['force']:g} | {poles(r['dominant_poles'])} | {poles(p['dominant_poles'])} | "
            f"{num(r['static_gain_theta_per_F'])} | {num(p['static_gain_theta_per_F'])} | "
            f"{poles(r['zeros_F_to_x'])} | {poles(p['zeros_F_to_x'])} |"
        )
    names = sorted({n for r in rows for n in r["closed_loop"]})
    if names:
        lines += [
            "",
            "Closed-loop spectral radius at the control period (> 1: unstable):",
            "",
            "| f (N) | " + " | ".join(f"{n} MuJoCo | {n} paper" for n in names) + " |",
            "|---|" + "---|---|" * len(names),
        ]
        for r in rows:
            cells = []
            for n in names:
                c = r["closed_loop"].get(n)
                cells += (
                    ["dynamic", "dynamic"]
                    if c is None
                    else [f"{c['mujoco_spectral_radius']:.4f}", f"{c['paper_spectral_radius']:.4f}"]
                )
            lines.append(f"| {r['force']:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def check_forces(forces: Sequence[float]) -> tuple[float, ...]:
    """Forces for a linearisation: finite and > 0, at least one."""
    out = tuple(float(v) for v in forces)
    if not out or not all(math.isfinite(v) and v > 0 for v in out):
        raise ConfigError(f"forces {list(forces)!r}; expected one or more numbers > 0 (N)")
    if len(set(out)) != len(out):
        dup = next(v for v in out if out.count(v) > 1)
        raise ConfigError(f"forces {list(forces)!r} name {dup:g} N twice; give each once")
    return out


@dataclass(frozen=True)
class LinearizeRequest:
    """One ``linearize`` run, decoded and checked.

    Attributes:
        plant: The plant (a MuJoCo chain), built once.
        plant_config: Its ``[plant]`` table (kind and fields), for the saved model's meta.
        forces: The forces to linearise at (N).
        controllers: Controller name -> the controller whose closed loop is reported.
        grid: Forces of the fine grid (0: none).
        save_model: Also write the full-state model over the grid.
        design_file: The file the controllers were designed on (None: the paper model).
    """

    plant: Any
    plant_config: dict[str, Any]
    forces: tuple[float, ...]
    controllers: dict[str, Any]
    grid: int = 200
    save_model: bool = False
    design_file: str | None = None


def linearize_request(
    plant: Any,
    plant_config: dict[str, Any],
    forces: Sequence[float],
    controllers: Sequence[str],
    *,
    grid: int = 200,
    save_model: bool = False,
    design: Any = None,
    design_file: str | None = None,
) -> LinearizeRequest:
    """Check ``forces`` on ``plant`` and build each controller (on ``design`` or the paper's)."""
    from vaisdc_mj.controllers import make_controller

    forces = check_forces(forces)
    plant.check_forces(forces)
    paper = PaperDesignModel(plant.design_params)
    ctrls = {n: make_controller(n, design or paper, 0.02) for n in controllers}
    return LinearizeRequest(plant, dict(plant_config), forces, ctrls, grid, save_model, design_file)


def run_linearize(
    req: LinearizeRequest, out: Any, progress: Callable[[str], None] | None = None
) -> str:
    """Linearise, analyse and write ``linearize.json`` and ``linearize.md`` (returned) in ``out``.

    With ``save_model`` also ``full_state_model.json``: the plant's full linearisation
    over the grid (the oracle's design model).
    """
    from vaisdc_mj.model.provenance import write_json, write_text

    say = progress or (lambda _m: None)
    plant, forces = req.plant, req.forces
    paper = PaperDesignModel(plant.design_params)
    rows, maps = [], []
    for f in forces:
        say(f"linearising at f = {f:g} N")
        lin = linearize_plant(plant, f)
        rows.append(analyse(lin, paper, req.controllers))
        maps.append((f, lin.A, full_state_rows(lin, plant)))
    onset = buckling_onset(plant, 0.05, 2.0 * max(forces))
    reach = max(2.0 * max(forces), ONSET_RANGE)
    if plant.layout.elastic is not None:  # (past its fitted range the law is no tissue's)
        reach = min(reach, plant.layout.force_range[1])
    onsets = held_onsets(plant, reach)
    onsets["law_limited"] = plant.layout.elastic is not None
    s = plant.settings
    title = f"MuJoCo N = {plant.layout.segments}, {s.base} base, {s.tissue}"
    seen = observability_report(maps)
    fine = None
    lo, hi = min(forces), max(forces)
    if req.grid and hi > lo:
        say(f"the fine grid: {req.grid} forces from {lo:g} to {hi:g} N")
        fine = band(plant, lo, hi, n=req.grid, gains=req.controllers)
    if req.save_model:
        _save_full_state(req, out, say)
    config = {
        "plant": s,
        "forces": forces,
        "controllers": list(req.controllers),
        "grid": req.grid,
        "design_model": req.design_file,
        "save_model": req.save_model,
    }
    write_json(
        out / "linearize.json",
        {
            "config": config,
            "buckling_onset": onset,
            "forces": rows,
            "band": fine,
            "observability": seen,
            "held_base_onsets": onsets,
        },
    )
    md = linearize_markdown(rows, title, onset, onsets)
    if fine is not None:
        md += "\n" + band_markdown(fine, title)
    md += "\n" + observability_markdown(seen, title)
    write_text(out / "linearize.md", md)
    return md


def _save_full_state(req: LinearizeRequest, out: Any, say: Callable[[str], None]) -> None:
    from vaisdc_mj.model.design_files import save_design_model
    from vaisdc_mj.model.provenance import code_revision, config_hash, versions

    lo, hi = min(req.forces), max(req.forces)  # (one force: a model of that force alone)
    nodes = force_grid(req.plant, lo, hi, max(req.grid, 2))[0] if hi > lo else [lo]
    say(f"the full-state model: {len(nodes)} forces from {lo:g} to {hi:g} N")
    cfg = req.plant_config
    meta = {
        "plant": cfg,
        "plant_hash": config_hash(cfg),
        "versions": versions(),
        "code": code_revision(),
    }
    save_design_model(full_state_model(req.plant, nodes, 0.02, meta), out / "full_state_model.json")
