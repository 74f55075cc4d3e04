"""State mapping of the soft-tool chain, shared by the MuJoCo plant and the dm_control suite.

Everything here is derived from a compiled model (names, body offsets, joint
stiffness, the tissue numerics), so it works on any model the generator built,
whether it is driven through `MujocoPlant` or a ``dm_control`` ``Physics``.
"""

from __future__ import annotations

import functools
import math
import threading
from dataclasses import dataclass

import mujoco
import mujoco.rollout
import numba
import numpy as np
from scipy.optimize import brentq

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.plants.contact_law import mujoco_static_force
from vaisdc_mj.sim.scenarios import ForceBatch
from vaisdc_mj.sim.sensors import CURVATURE_STATIONS

__all__ = [
    "ChainLayout",
    "chord",
    "set_design_state",
    "set_tissue_force",
    "ChainRows",
    "OneChain",
    "rollout_inputs",
    "on_grid",
    "in_contact",
    "contact_from_xpos",
    "chord_rows",
    "measured_force",
    "chord_batch",
    "design_values",
    "base_moment",
    "curvature",
    "CURVATURE_STATIONS",
]


# The inputs a period lays out per physics step: the controls, and the ideal tissue's force
# at the tip (one MjData's rollout resets the inputs it is not given; none are used).
_INPUTS = int(mujoco.mjtState.mjSTATE_CTRL)
_INPUTS_IDEAL = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED)
_ALL_INPUTS = int(_INPUTS_IDEAL | mujoco.mjtState.mjSTATE_QFRC_APPLIED)
_FULLPHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS
_POOLS = threading.local()


def rollout_inputs(
    m: mujoco.MjModel, d: mujoco.MjData, start: np.ndarray, inputs: np.ndarray
) -> None:
    """Step ``d`` from ``start`` (mjSTATE_FULLPHYSICS) through ``inputs`` in one call.

    ``inputs`` (n, ninput) are per-step inputs as `ChainRows.inputs` keeps them (the
    controls, then on the ideal tissue the applied forces); the solver starts from
    ``d``'s warm start, as the run it replays did.
    """
    n = inputs.shape[0]
    spec = _INPUTS if inputs.shape[1] == m.nu else _INPUTS_IDEAL
    _rollout_pool().rollout(
        [m],
        [d],
        np.ascontiguousarray(start, dtype=float).reshape(1, -1),
        np.ascontiguousarray(inputs, dtype=float).reshape(1, n, -1),
        control_spec=spec,
        skip_checks=True,
        nstep=n,
        initial_warmstart=d.qacc_warmstart.copy().reshape(1, -1),
        state=np.empty((1, n, start.size)),
    )


def _rollout_pool() -> mujoco.rollout.Rollout:
    # One calling-thread rollout per Python thread (nthread 0 starts no pool).
    pool = getattr(_POOLS, "pool", None)
    if pool is None:
        pool = _POOLS.pool = mujoco.rollout.Rollout(nthread=0)
    return pool


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(model, kind, name)
    if i < 0:
        raise ConfigError(f"MuJoCo model has no {kind.name[6:].lower()} named {name!r}")
    return i


@dataclass(frozen=True)
class ElasticPad:
    """The elastic rung's anchor law, read from the compiled model's numerics.

    The pad rides on its anchor through a spring ``k_s`` and damper ``c`` (the joint
    ``tissue_slide``); the press actuator is the anchor: advanced by ``s`` towards the
    tool, it applies ``k_s s + c s'``. `anchor` is the static law inverted: the advance
    at which the straight tool at rest feels ``f`` (the contact's penetration at ``f``
    plus the series spring's ``f / k_s``), tabulated on 8001 penetrations.

    Attributes:
        kappa: The contact's static law's scale (`contact_law.mujoco_static_force`).
        solimp: The contact's solimp.
        k_s: The series spring (N/m).
        c: The series damper (N s/m).
        lateral: qpos addresses of the pad's lateral springs (x, y).
        lateral_v: Their dof addresses.
        table_f: Forces of the table (N, ascending from 0).
        table_s: The anchor's advance at each (m).
    """

    kappa: float
    solimp: tuple[float, ...]
    k_s: float
    c: float
    lateral: tuple[int, int]
    lateral_v: tuple[int, int]
    table_f: np.ndarray
    table_s: np.ndarray

    def contact_force(self, r: np.ndarray | float) -> np.ndarray:
        """The contact's static force (N) at penetration ``r`` (m)."""
        return mujoco_static_force(r, self.kappa, self.solimp)

    def anchor(self, f: np.ndarray | float) -> np.ndarray:
        """The anchor's advance (m) at which the straight tool at rest feels ``f`` (N)."""
        return np.interp(f, self.table_f, self.table_s)

    def press(self, f: np.ndarray, h: float, moved: np.ndarray | None = None) -> np.ndarray:
        """Press controls for steps with forces ``f[..., :-1]`` (N), ``f[..., -1]`` after.

        The anchor moves linearly between the steps' advances: ``k_s s_j + c (s_{j+1} -
        s_j) / h``; ``moved``: the tissue's own displacement towards the tool (m, as
        ``f``; respiration), added to the advance.
        """
        s = self.anchor(f)
        if moved is not None:
            s = s + moved
        return self.k_s * s[..., :-1] + self.c * np.diff(s, axis=-1) / h

    @classmethod
    def from_model(cls, m: mujoco.MjModel, f_hi: float) -> ElasticPad:
        """Read the pad from ``m``'s numerics ``elastic_contact`` and ``elastic_spring``."""
        contact, spring = _numeric(m, "elastic_contact"), _numeric(m, "elastic_spring")
        J = mujoco.mjtObj.mjOBJ_JOINT
        lat = [_id(m, J, f"tissue_lateral_{a}") for a in ("x", "y")]
        kappa, solimp = float(contact[0]), tuple(float(v) for v in contact[1:6])
        k_s, c = float(spring[0]), float(spring[1])
        f, s = _anchor_table(kappa, solimp, k_s, f_hi)
        return cls(
            kappa=kappa,
            solimp=solimp,
            k_s=k_s,
            c=c,
            lateral=(int(m.jnt_qposadr[lat[0]]), int(m.jnt_qposadr[lat[1]])),
            lateral_v=(int(m.jnt_dofadr[lat[0]]), int(m.jnt_dofadr[lat[1]])),
            table_f=f,
            table_s=s,
        )


def _numeric(m: mujoco.MjModel, name: str) -> np.ndarray:
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    if i < 0:
        raise ConfigError(f"MuJoCo model has no numeric named {name!r}")
    adr, size = int(m.numeric_adr[i]), int(m.numeric_size[i])
    return np.array(m.numeric_data[adr : adr + size])


@functools.lru_cache(maxsize=64)
def _anchor_table(
    kappa: float, solimp: tuple[float, ...], k_s: float, f_hi: float
) -> tuple[np.ndarray, np.ndarray]:
    # Penetrations out to 50 N (the linearisation's onset search goes to 40 N, past the
    # fitted range: MuJoCo's law continues there), spaced so the forces are dense too.
    r_hi = 1e-3
    while float(mujoco_static_force(r_hi, kappa, solimp)) < max(50.0, 2.0 * f_hi):
        r_hi *= 1.5
    r = r_hi * np.linspace(0.0, 1.0, 8001) ** 1.5
    f = mujoco_static_force(r, kappa, solimp)
    s = r + f / k_s
    f.setflags(write=False)
    s.setflags(write=False)
    return f, s


@dataclass(frozen=True)
class ChainLayout:
    """Indices and geometry of a compiled soft-tool model.

    Attributes:
        segments: N.
        slider_q: qpos address of the slider.
        slider_v: dof address of the slider.
        hinge_q: qpos addresses of the hinges, base first.
        hinge_v: dof addresses of the hinges.
        lengths: Rigid piece lengths (m).
        hinge_positions: Hinge positions along the tool (m).
        stiffness: Hinge stiffness (N m/rad).
        tip: Tip body id.
        motor: Base motor actuator id.
        gear: Motor gear (N per unit control).
        ideal: True when the model has no tissue (ideal force mode).
        press: Tissue press actuator id (-1 when ideal).
        press_gear: The press's gear (negative: it pushes towards the base).
        tissue_q: qpos address of the tissue slide (-1 when ideal).
        tissue_v: dof address of the tissue slide (-1 when ideal).
        track_q: qpos address of the tissue's lateral track (-1 when ideal or world-fixed).
        track_v: dof address of the tissue's lateral track (-1 when ideal or world-fixed).
        spring_q: qpos address of the spring joint behind a world-fixed block's face (-1:
            none; the axial rung's compliance is its contact's).
        spring_v: dof address of that spring joint (-1: none).
        tip_geom: Geom id of the tip sphere.
        tissue_geom: Geom id of the tissue block (-1 when ideal).
        tissue_half: The block's half-width and half-height (m).
        touch: sensordata address of the tissue force (-1 when ideal).
        base_moment: sensordata address of the base-moment sensor's hinge-axis entry (the
            moment the base exerts on the tool about the base hinge; -1: the model has
            none).
        curvature: sensordata addresses of the curvature stations' ``tendonpos`` sensors
            (`CURVATURE_STATIONS` of them; -1: the model has no such station).
        tissue_z0: Tissue body height in the model (m).
        tip_radius: Tip sphere radius (m).
        tissue_stiffness: Tissue contact stiffness K (N/m).
        u_range: The base force the motor can apply ``(lo, hi)`` (N): its
            ``ctrlrange`` times its gear (infinite when not ``ctrllimited``).
        force_range: The tissue force the press can apply ``(lo, hi)`` (N); in
            ideal mode any force; on the elastic rung the forces its law was fitted to.
        elastic: The elastic rung's pad and anchor (None on the other rungs).
    """

    segments: int
    slider_q: int
    slider_v: int
    hinge_q: np.ndarray
    hinge_v: np.ndarray
    lengths: np.ndarray
    hinge_positions: np.ndarray
    stiffness: np.ndarray
    tip: int
    motor: int
    gear: float
    ideal: bool
    press: int = -1
    press_gear: float = -1.0
    tissue_q: int = -1
    tissue_v: int = -1
    track_q: int = -1
    track_v: int = -1
    spring_q: int = -1
    spring_v: int = -1
    tip_geom: int = -1
    tissue_geom: int = -1
    tissue_half: tuple[float, float] = (0.0, 0.0)
    touch: int = -1
    base_moment: int = -1
    curvature: tuple[int, ...] = (-1,) * CURVATURE_STATIONS
    tissue_z0: float = 0.0
    tip_radius: float = 0.0
    tissue_stiffness: float = 0.0
    u_range: tuple[float, float] = (-math.inf, math.inf)
    force_range: tuple[float, float] = (-math.inf, math.inf)
    elastic: ElasticPad | None = None

    @classmethod
    def from_model(cls, m: mujoco.MjModel) -> ChainLayout:
        """Read the layout from a compiled soft-tool model.

        Long: one field per named element of the compiled model, read in one pass.
        """
        J, B, A = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_ACTUATOR
        N = 0
        while mujoco.mj_name2id(m, J, f"hinge_{N + 1}") >= 0:
            N += 1
        if N == 0:
            raise ConfigError("MuJoCo model has no joint named 'hinge_1'")
        hinges = [_id(m, J, f"hinge_{i}") for i in range(1, N + 1)]
        bodies = [_id(m, B, f"segment_{i}") for i in range(2, N + 1)] + [_id(m, B, "tip")]
        lengths = np.array([float(m.body_pos[b, 2]) for b in bodies])
        motor = _id(m, A, "motor")
        slider = _id(m, J, "slider")
        common = dict(
            segments=N,
            slider_q=int(m.jnt_qposadr[slider]),
            slider_v=int(m.jnt_dofadr[slider]),
            hinge_q=np.array([m.jnt_qposadr[j] for j in hinges]),
            hinge_v=np.array([m.jnt_dofadr[j] for j in hinges]),
            lengths=lengths,
            hinge_positions=np.concatenate([[0.0], np.cumsum(lengths)[:-1]]),
            stiffness=np.array([float(m.jnt_stiffness[j]) for j in hinges]),
            tip=_id(m, B, "tip"),
            motor=motor,
            gear=float(m.actuator_gear[motor, 0]),
            u_range=_force_range(m, motor),
            base_moment=_base_moment_address(m),
            curvature=_curvature_addresses(m),
            tip_geom=_id(m, mujoco.mjtObj.mjOBJ_GEOM, "tip_geom"),
        )
        if mujoco.mj_name2id(m, B, "tissue") < 0:
            return cls(ideal=True, **common)
        slide = _id(m, J, "tissue_slide")
        k_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, "tissue_stiffness")
        if k_id < 0:
            raise ConfigError("MuJoCo model has no numeric named 'tissue_stiffness'")
        press = _id(m, A, "tissue_press")
        track = mujoco.mj_name2id(m, J, "tissue_track")  # -1: a world-fixed block
        spring = mujoco.mj_name2id(m, J, "tissue_spring")  # its face's spring, if any
        box = _id(m, mujoco.mjtObj.mjOBJ_GEOM, "tissue_geom")
        force_range = _force_range(m, press, sign=-1.0)  # f = -gear * ctrl
        elastic = None
        if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, "elastic_contact") >= 0:
            force_range = tuple(float(v) for v in _numeric(m, "elastic_force_range")[:2])
            force_range = (0.0, force_range[1])  # (0: no contact; below lo the fit is linear)
            elastic = ElasticPad.from_model(m, force_range[1])
        return cls(
            ideal=False,
            press=press,
            press_gear=float(m.actuator_gear[press, 0]),
            force_range=force_range,
            elastic=elastic,
            tissue_q=int(m.jnt_qposadr[slide]),
            tissue_v=int(m.jnt_dofadr[slide]),
            track_q=int(m.jnt_qposadr[track]) if track >= 0 else -1,
            track_v=int(m.jnt_dofadr[track]) if track >= 0 else -1,
            spring_q=int(m.jnt_qposadr[spring]) if spring >= 0 else -1,
            spring_v=int(m.jnt_dofadr[spring]) if spring >= 0 else -1,
            tissue_geom=box,
            tissue_half=(float(m.geom_size[box, 0]), float(m.geom_size[box, 2])),
            touch=int(m.sensor_adr[_id(m, mujoco.mjtObj.mjOBJ_SENSOR, "tissue_force")]),
            tissue_z0=float(m.body_pos[_id(m, B, "tissue"), 2]),
            tip_radius=float(m.geom_size[_id(m, mujoco.mjtObj.mjOBJ_GEOM, "tip_geom"), 0]),
            tissue_stiffness=float(m.numeric_data[m.numeric_adr[k_id]]),
            **common,
        )

    def shape(self) -> np.ndarray:
        """Relative hinge rotations of the static lateral-tip-load shape (summing to 1).

        With a free base hinge (or N = 1) all of it goes to the base hinge.
        """
        k = self.stiffness
        w = np.zeros(self.segments)
        if k[0] == 0 or self.segments == 1:
            w[0] = 1.0
            return w
        l = float(self.lengths.sum())
        w = (l - self.hinge_positions) / k
        return w / w.sum()


def _force_range(m: mujoco.MjModel, act: int, sign: float = 1.0) -> tuple[float, float]:
    """The force ``sign * gear * ctrl`` actuator ``act`` can exert over its ctrlrange."""
    if not m.actuator_ctrllimited[act]:
        return (-math.inf, math.inf)
    g = sign * float(m.actuator_gear[act, 0])
    a, b = (g * float(v) for v in m.actuator_ctrlrange[act])
    return (min(a, b), max(a, b))


class ChainRows:
    """Simulations of one chain model as rows of arrays: the one physics-stepping kernel.

    `advance` is the only code that steps the chain's physics: `MujocoPlant` and the
    suite's `Physics` step one MjData through `OneChain` (a batch of one), and
    `vaisdc_mj.sim.batch.ChainBatch` steps many simulations in ``mujoco.batch``.

    The time rule: physics step ``i`` of an episode starts at exactly ``t = i h``
    (``h`` the model's timestep): the tissue force held over it is ``f(i h)``, and
    `advance` puts the simulation's clock on that grid at the end of every call (where
    MuJoCo's running sum of ``h`` would drift by rounding), so a sample's time is the
    clock, ``i h``, for one simulation, a batch and the suite alike.

    Subclasses bind ``qpos``, ``qvel``, ``ctrl`` and ``xfrc`` as ``(n, ...)`` arrays that
    write through to MuJoCo (one MjData: its own arrays, every row selected by ``...``),
    and define the clock, the physics step and the end-of-period forward.
    """

    layout: ChainLayout
    timestep: float
    n: int
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    xfrc: np.ndarray
    #: When a list, each period's per-step inputs are appended to it (``(rows, n, ninput)``
    #: in the layout MuJoCo's rollout takes), so a run can be replayed in one call.
    inputs: list[np.ndarray] | None = None

    def clock(self, sel: slice | np.ndarray) -> np.ndarray:
        """The clocks (s) of rows ``sel``."""
        raise NotImplementedError

    def set_clock(self, sel: slice | np.ndarray, t: np.ndarray) -> None:
        """Set the clocks of rows ``sel`` to ``t`` (s)."""
        raise NotImplementedError

    def _rollout(self, bid: np.ndarray | None, control: np.ndarray, spec: int) -> None:
        # Rows bid (None: all) advanced control.shape[1] physics steps in one call, the
        # inputs in spec (_INPUTS or _INPUTS_IDEAL) set from control before each.
        raise NotImplementedError

    def _mj_forward(self, bid: np.ndarray | None) -> None:
        raise NotImplementedError  # the end-of-period state checks and forward

    def advance(self, ids: np.ndarray | None, forces: ForceBatch, n: int) -> np.ndarray:
        """``n`` physics steps of rows ``ids`` (sorted, unique; None: all), ``f`` per step.

        One physics call per period: the force ``f(i h)`` of every step (the press
        control, or the ideal force at the tip: ``forces`` holds every row's profile, row
        ``i`` for simulation ``i``) is laid out as the rows' per-step inputs and MuJoCo's
        rollout sets them before each step. After the last: the clock set to ``i h``, and
        ``mj_forward``, so that sensors (the touch force) and contacts are those of the
        new state.

        Returns:
            The rows' clocks at the end (s).
        """
        lay, h = self.layout, self.timestep
        ids = np.arange(self.n) if ids is None else np.asarray(ids)
        bid, sel = (None, ...) if ids.size == self.n else (ids, ids)
        i0 = np.rint(self.clock(sel) / h)  # each row's physics step count, from its clock
        t = (i0[:, None] + np.arange(n + 1)) * h
        # (the elastic rung's anchor moves between the steps' advances: it needs the next)
        f = forces(ids, t if lay.elastic is not None else t[:, :n])
        # Every step's inputs per row: mjSTATE_CTRL, and for the ideal tissue (a force at
        # the tip body) mjSTATE_XFRC_APPLIED after it.
        k, nu = ids.size, self.ctrl.shape[-1]
        held = [self.ctrl[sel].reshape(k, -1)]
        if lay.ideal:
            held.append(self.xfrc[sel].reshape(k, -1))
        control = np.repeat(np.concatenate(held, 1)[:, None, :], n, axis=1)
        if lay.ideal:  # the force at the tip body, along -z
            control[:, :, nu + 6 * lay.tip + 2] = -f
        elif lay.elastic is not None:  # the anchor's spring and damper, in newtons
            moved = forces.displacement(ids, t) if forces.moving else None
            control[:, :, lay.press] = lay.elastic.press(f, h, moved) / -lay.press_gear
        else:  # a negative gear pushes towards the base
            control[:, :, lay.press] = -f / lay.press_gear
        if self.inputs is not None:
            self.inputs.append(control)
        if n > 0:
            self._rollout(bid, control, _INPUTS_IDEAL if lay.ideal else _INPUTS)
        if lay.ideal:
            self.xfrc[sel, lay.tip, 2] = 0.0  # applied per step, never left behind
        self.set_clock(sel, t[:, n])  # on the grid again: MuJoCo's sum of h drifts
        self._mj_forward(bid)
        return t[:, n]


class OneChain(ChainRows):
    """One MjData as a batch of one row (`ChainRows`): its own arrays, indexed by ``...``."""

    def __init__(self, m: mujoco.MjModel, d: mujoco.MjData, layout: ChainLayout) -> None:
        self.m, self.d, self.layout, self.n = m, d, layout, 1
        self.timestep = float(m.opt.timestep)
        self.qpos, self.qvel, self.ctrl, self.xfrc = d.qpos, d.qvel, d.ctrl, d.xfrc_applied
        self._start = np.empty((1, mujoco.mj_stateSize(m, _FULLPHYSICS)))
        self._warm = np.empty((1, m.nv))
        self._bufs: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def clock(self, sel: slice | np.ndarray) -> np.ndarray:  # noqa: D102
        return np.array([self.d.time])

    def set_clock(self, sel: slice | np.ndarray, t: np.ndarray) -> None:  # noqa: D102
        self.d.time = float(t[0])

    def _rollout(self, bid: np.ndarray | None, control: np.ndarray, spec: int) -> None:
        m, d, n = self.m, self.d, control.shape[1]
        bufs = self._bufs.get(n)
        if bufs is None:  # (the period's inputs and rollout's per-step record, by length)
            size = m.nu + m.nv + 6 * m.nbody
            bufs = self._bufs[n] = (np.empty((1, n, size)), np.empty((1, n, self._start.size)))
        inputs, out = bufs
        # MuJoCo's rollout resets the inputs it is not given: the applied forces a caller
        # set are held over the period as given (as a batch leaves them).
        nu, nq = m.nu, m.nu + m.nv
        inputs[0, :, :nu] = control[0, :, :nu]
        inputs[0, :, nu:nq] = d.qfrc_applied
        inputs[0, :, nq:] = control[0, :, nu:] if spec != _INPUTS else d.xfrc_applied.ravel()
        mujoco.mj_getState(m, d, self._start[0], _FULLPHYSICS)
        self._warm[0] = d.qacc_warmstart  # (rollout starts the solver from zeros otherwise)
        warned = d.warning.number.copy()  # rollout clears the counters; the plant keeps them
        _rollout_pool().rollout(
            [m],
            [d],
            self._start,
            inputs,
            control_spec=_ALL_INPUTS,
            skip_checks=True,
            nstep=n,
            initial_warmstart=self._warm,
            state=out,
        )
        d.warning.number[:] += warned

    def _mj_forward(self, bid: np.ndarray | None) -> None:
        # Checked as mj_step and mujoco.batch's forward check a state (a huge or non-finite
        # qpos or qvel is a MuJoCo warning), so that a plant alone and a batch agree on it.
        mujoco.mj_checkPos(self.m, self.d)
        mujoco.mj_checkVel(self.m, self.d)
        mujoco.mj_forward(self.m, self.d)


def on_grid(timestep: float, steps: int) -> np.ndarray:
    """The start times ``i h`` of physics steps ``i = 0..steps`` (`ChainRows`'s time rule)."""
    return np.arange(steps + 1) * float(timestep)


def in_contact(lay: ChainLayout, d: mujoco.MjData) -> bool | None:
    """Whether the tip touches the tissue; None in ideal mode.

    The tip sphere penetrates the block's lower face (and lies under it): the
    contact MuJoCo computes between them, read from the geometry so that a batch
    of simulations decides it with the same arithmetic (`contact_from_xpos`).
    """
    if lay.ideal:
        return None
    return contact_from_xpos(lay, d.geom_xpos)


def contact_from_xpos(lay: ChainLayout, geom_xpos: np.ndarray) -> bool | np.ndarray:
    """`in_contact` from ``geom_xpos``.

    One simulation's (ngeom, 3) gives a bool; a batch's rows (n, ngeom, 3) give a
    bool per row, with the same arithmetic.
    """
    tip, box = geom_xpos[..., lay.tip_geom, :], geom_xpos[..., lay.tissue_geom, :]
    hx, hz = lay.tissue_half
    pen = (tip[..., 2] + lay.tip_radius) - (box[..., 2] - hz)
    touching = (pen > 0.0) & (np.abs(tip[..., 0] - box[..., 0]) < hx)
    return bool(touching) if touching.ndim == 0 else touching


def design_values(m: mujoco.MjModel) -> tuple[float, float, float]:
    """``(M, m, l)``: base body mass, tip body mass, pivot-to-tip distance at qpos0."""
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    B, S = mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_SITE
    pivot = d.site_xpos[_id(m, S, "base_pivot")]
    tip = d.site_xpos[_id(m, S, "tip_site")]
    return (
        float(m.body_mass[_id(m, B, "base")]),
        float(m.body_mass[_id(m, B, "tip")]),
        float(np.linalg.norm(tip - pivot)),
    )


def chord(lay: ChainLayout, d: mujoco.MjData) -> tuple[float, float, float, float]:
    """``(theta, thetadot, px, pz)``: chord angle, its rate and the tip offset from the pivot.

    Planar chain: link angles are running sums of the hinge angles. atan2 wraps at
    pi; the length-weighted mean link angle is unwrapped and close, and picks the
    branch. Compiled (numba): the observer runs every control step of every sweep
    run, and as numpy calls it cost about 35 us.
    """
    return _chord(d.qpos, d.qvel, lay.hinge_q, lay.hinge_v, lay.lengths)[:4]


def chord_rows(lay: ChainLayout, qpos: np.ndarray, qvel: np.ndarray) -> tuple[float, float]:
    """``(theta, thetadot)`` from one simulation's ``qpos`` and ``qvel`` (a batch's rows)."""
    out = _chord(qpos, qvel, lay.hinge_q, lay.hinge_v, lay.lengths)
    return out[0], out[1]


def chord_batch(
    lay: ChainLayout, qpos: np.ndarray, qvel: np.ndarray, ids: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(theta, thetadot)`` of a batch's simulations ``ids``: `chord_rows` per row."""
    out = np.empty((len(ids), 2))
    _chord_many(
        qpos, qvel, np.asarray(ids, dtype=np.int64), lay.hinge_q, lay.hinge_v, lay.lengths, out
    )
    return out[:, 0], out[:, 1]


@numba.njit(cache=True)
def _chord_many(
    qpos: np.ndarray,
    qvel: np.ndarray,
    ids: np.ndarray,
    iq: np.ndarray,
    iv: np.ndarray,
    L: np.ndarray,
    out: np.ndarray,
) -> None:
    for j in range(ids.shape[0]):
        r = _chord(qpos[ids[j]], qvel[ids[j]], iq, iv, L)
        out[j, 0], out[j, 1] = r[0], r[1]


@numba.njit(cache=True)
def _chord(
    qpos: np.ndarray, qvel: np.ndarray, iq: np.ndarray, iv: np.ndarray, L: np.ndarray
) -> tuple[float, float, float, float, float, float]:
    # (theta, thetadot, px, pz, vx, vz): chord, tip offset and tip velocity.
    ang = rate = px = pz = vx = vz = ref = total = 0.0
    for k in range(iq.shape[0]):
        ang += qpos[iq[k]]
        rate += qvel[iv[k]]
        s, c = math.sin(ang), math.cos(ang)
        px += L[k] * s
        pz += L[k] * c
        vx += L[k] * c * rate
        vz -= L[k] * s * rate
        ref += L[k] * ang
        total += L[k]
    th = math.atan2(px, pz)
    th += 2.0 * math.pi * np.rint((ref / total - th) / (2.0 * math.pi))
    return th, (pz * vx - px * vz) / (px * px + pz * pz), px, pz, vx, vz


def _tip_axial_velocity(lay: ChainLayout, d: mujoco.MjData) -> float:
    return _chord(d.qpos, d.qvel, lay.hinge_q, lay.hinge_v, lay.lengths)[5]


def set_design_state(
    lay: ChainLayout, m: mujoco.MjModel, d: mujoco.MjData, z0: tuple[float, ...], f0: float
) -> None:
    """Put the chain in design state ``z0`` with the tissue preloaded by ``f0``; mj_forward.

    The chord angle is reached by bending the chain in its static lateral-load
    shape (exactly, by root finding); the chord rate likewise.

    Long: the chain's bend and the tissue's preload depend on each other (a bent tip moves
    the face), solved in one place for every rung.
    """
    x0, th0, xd0, thd0 = (float(v) for v in z0)
    d.qpos[lay.slider_q] = x0
    d.qvel[lay.slider_v] = xd0
    if lay.track_q >= 0:  # the block on its frictionless rail, at rest under the base
        d.qpos[lay.track_q], d.qvel[lay.track_v] = x0, 0.0
    w = lay.shape()
    d.qpos[lay.hinge_q] = 0.0
    if th0 != 0.0:

        def err(a: float) -> float:
            d.qpos[lay.hinge_q] = a * w
            return chord(lay, d)[0] - th0

        span = 4.0 * abs(th0) + 0.5
        d.qpos[lay.hinge_q] = brentq(err, -span, span, xtol=1e-14) * w
    d.qvel[lay.hinge_v] = w
    unit = chord(lay, d)[1]
    d.qvel[lay.hinge_v] = w * (thd0 / unit if unit != 0 else 0.0)
    if not lay.ideal:
        mujoco.mj_kinematics(m, d)
        touch_q = float(d.xpos[lay.tip, 2]) + lay.tip_radius - lay.tissue_z0
        d.qvel[lay.tissue_v] = _tip_axial_velocity(lay, d)
        set_tissue_force(lay, d, f0)
        if lay.elastic is not None:
            _rest_pad(lay, m, d, f0, touch_q)
            mujoco.mj_forward(m, d)
            return
        if lay.spring_q >= 0:  # the face's spring compressed by f0 / K, at rest
            d.qpos[lay.spring_q] = f0 / lay.tissue_stiffness
            d.qvel[lay.spring_v] = 0.0
            touch_q -= f0 / lay.tissue_stiffness  # the face sits that far from the backing
        if f0 > 0:
            # The penetration whose contact force is f0: f0 / K for a straight tool,
            # found exactly for a bent one (its tip then moves along the axis too).
            def excess(pen: float) -> float:
                d.qpos[lay.tissue_q] = touch_q - pen
                mujoco.mj_forward(m, d)
                return float(d.sensordata[lay.touch]) - f0

            static = f0 / lay.tissue_stiffness
            hi = 2.0 * static
            while excess(hi) < 0 and hi < 0.05:
                hi *= 2.0
            lo = 1e-12
            if excess(lo) < 0 < excess(hi):
                d.qpos[lay.tissue_q] = touch_q - brentq(excess, lo, hi, xtol=1e-12)
            else:
                # A bent chain far from equilibrium (above its buckling load) pushes the tip
                # along the axis by itself: no penetration gives f0 at this instant, so
                # start from the static one and let the contact settle.
                d.qpos[lay.tissue_q] = touch_q - static
        else:
            d.qpos[lay.tissue_q] = touch_q
    mujoco.mj_forward(m, d)


def _rest_pad(
    lay: ChainLayout, m: mujoco.MjModel, d: mujoco.MjData, f0: float, touch_q: float
) -> None:
    """The elastic pad at rest against the tip, its anchor advanced for ``f0``.

    The anchor is where the straight tool at rest feels ``f0``; the pad sits where the
    contact's static force balances the series spring, ``F(r) = k_s (q + s)``: a bent tool
    (its tip nearer the base) feels less, as a displacement-driven tissue gives.
    """
    pad = lay.elastic
    assert pad is not None
    s0 = float(pad.anchor(f0))
    d.qpos[list(pad.lateral)] = 0.0
    d.qvel[list(pad.lateral_v)] = 0.0
    if f0 <= 0:
        d.qpos[lay.tissue_q] = touch_q
        return

    def excess(q: float) -> float:  # the contact's push less the spring's pull
        return float(pad.contact_force(touch_q - q)) - pad.k_s * (q + s0)

    lo = touch_q - 1.0  # deep: the contact wins
    if excess(touch_q) < 0:
        d.qpos[lay.tissue_q] = brentq(excess, lo, touch_q, xtol=1e-15)
    else:  # the anchor holds the pad clear of the tip: its spring at rest
        d.qpos[lay.tissue_q] = -s0


def set_tissue_force(
    lay: ChainLayout,
    d: mujoco.MjData,
    f: float,
    f_next: float | None = None,
    h: float = 0.0,
    moved: np.ndarray | None = None,
) -> None:
    """Apply the tissue force ``f``: the press control, or the ideal force at the tip.

    On the elastic rung ``f`` names the anchor's advance (`ElasticPad.anchor`), moving
    towards ``f_next``'s over the step ``h`` (None: at rest); ``moved``: the tissue's own
    displacement at the step's start and end (m; respiration).
    """
    if lay.ideal:
        d.xfrc_applied[lay.tip, 2] = -f
    elif lay.elastic is not None:
        nxt = f if f_next is None else f_next
        push = lay.elastic.press(np.array([f, nxt]), h or 1.0, moved)[0]
        d.ctrl[lay.press] = push / -lay.press_gear
    else:
        d.ctrl[lay.press] = -f / lay.press_gear  # a negative gear pushes towards the base


def _base_moment_address(m: mujoco.MjModel) -> int:
    # The torque sensor's entry about the hinge axis (y in the site's frame).
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, "base_moment")
    return -1 if sid < 0 else int(m.sensor_adr[sid]) + 1


def _curvature_addresses(m: mujoco.MjModel) -> tuple[int, ...]:
    ids = [
        mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"curvature_{j}")
        for j in range(1, CURVATURE_STATIONS + 1)
    ]
    return tuple(-1 if i < 0 else int(m.sensor_adr[i]) for i in ids)


def curvature(lay: ChainLayout, sensordata: np.ndarray) -> np.ndarray:
    """The curvature stations' readings (1/m): each gauge's mean curvature, + towards +x.

    Shape ``(..., CURVATURE_STATIONS)`` for ``sensordata``'s one row or rows; NaN at a
    station the model does not have (a chain too short for it, a free base's pin).
    """
    out = np.full((*sensordata.shape[:-1], CURVATURE_STATIONS), np.nan)
    for j, adr in enumerate(lay.curvature):
        if adr >= 0:
            out[..., j] = sensordata[..., adr]
    return out


def base_moment(lay: ChainLayout, sensordata: np.ndarray) -> np.ndarray | float:
    """The tool's bending moment at its base (N m), positive when it bends towards +x.

    The base-moment sensor (MJCF ``torque``) gives the moment the base exerts on the tool
    about the base hinge: the hinge's spring and damping less its armature's inertia.
    Its negative is the bending moment the tool carries there, ``EI kappa(0)``; in a
    static state with an axial tip force ``f`` it is ``f (x_tip - x_base)`` (tested).
    NaN for a model without the sensor. ``sensordata``: one row or a batch's rows.
    """
    if lay.base_moment < 0:
        return np.full(sensordata.shape[:-1], np.nan) if sensordata.ndim > 1 else math.nan
    return -sensordata[..., lay.base_moment]


def measured_force(lay: ChainLayout, d: mujoco.MjData, f_applied: float) -> float:
    """The force the controller measures: the touch sensor, or the applied ``f`` if ideal."""
    return f_applied if lay.ideal else float(d.sensordata[lay.touch])
