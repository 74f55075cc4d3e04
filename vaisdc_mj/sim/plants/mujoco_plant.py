"""The MuJoCo plant: the soft-tool chain behind the same interface as the paper plant.

One control period is several physics steps with the input held; the tissue
force is held over each physics step (``f`` at the step's start), the same
discretisation the paper plant uses with ``force_sampling="substep"``
(docs/physics.md). The observer maps MuJoCo's state to the design state
``[x, theta, xdot, thetadot]`` with theta the base-to-tip chord angle, and the
measured force is the tip-tissue contact's normal force (the ``tissue_force``
touch sensor); in ``ideal`` mode it is the applied ``f``. Design values
(``M``, ``m``, ``l``) are read from the compiled model.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict
from typing import Any

import mujoco
import numpy as np

from vaisdc_mj.model.errors import ConfigError, NumericalError, all_finite
from vaisdc_mj.model.params import ModelParams
from vaisdc_mj.sim.plants.chain import (
    ChainLayout,
    OneChain,
    base_moment,
    chord,
    chord_rows,
    curvature,
    design_values,
    in_contact,
    measured_force,
    on_grid,
    set_design_state,
    set_tissue_force,
)
from vaisdc_mj.sim.plants.contract import Plant, PlantState, refuse_moving_tissue
from vaisdc_mj.sim.plants.mujoco_model import ChainModel, ChainSettings, build_model, describe_chain
from vaisdc_mj.sim.scenarios import ForceBatch, Scenario

__all__ = ["MujocoPlant", "state_indices"]


def state_indices(
    m: mujoco.MjModel, lay: ChainLayout
) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """The ``qpos`` and ``qvel`` indices of the chain's state and the state's names.

    Every joint's position and velocity but the tissue track's (the axial rung's block
    rides a frictionless lateral rail that nothing pushes, so its lateral coordinate stays
    where the reset put it and is no state of the tool; a world-fixed block has none).
    """
    tracked = lay.track_q >= 0
    qi = np.array([i for i in range(m.nq) if not (tracked and i == lay.track_q)])
    vi = np.array([i for i in range(m.nv) if not (tracked and i == lay.track_v)])
    names = []
    for j in range(m.njnt):
        if tracked and m.jnt_qposadr[j] == lay.track_q:
            continue
        names.append(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j))
    return qi, vi, (*names, *(f"{n}_dot" for n in names))


class MujocoPlant(Plant):
    """The soft-tool chain in MuJoCo (see the module docstring).

    Args:
        settings: Which chain to build (segments, tissue mode, overrides).
    """

    kind = "mujoco"

    def __init__(self, settings: ChainSettings | None = None) -> None:
        self.settings = settings or ChainSettings()
        self.chain: ChainModel = build_model(self.settings)
        self.model = self.chain.model
        self.data = mujoco.MjData(self.model)
        self.layout = ChainLayout.from_model(self.model)
        self._rows = OneChain(self.model, self.data, self.layout)
        self._forces: ForceBatch | None = None
        self.ideal = self.layout.ideal
        M, m, l = design_values(self.model)
        self._params = ModelParams(M=M, m=m, l=l)
        self._scenario: Scenario | None = None
        self._substeps = 0
        self._qi, self._vi, self.state_names = state_indices(self.model, self.layout)

    @property
    def design_params(self) -> ModelParams:
        """``M`` (base body), ``m`` (tip body) and ``l`` (pivot to tip) from the model."""
        return self._params

    def describe(self) -> dict[str, Any]:
        """Plant kind, settings, derived chain values and design parameters."""
        p = self._params
        return {
            "kind": self.kind,
            "tissue": self.settings.tissue,
            "settings": {k: v for k, v in asdict(self.settings).items() if k != "model_dir"},
            "chain": describe_chain(self.chain),
            "integrator": mujoco.mjtIntegrator(self.model.opt.integrator).name,
            "timestep": self.timestep,
            "params": {"M": p.M, "m": p.m, "l": p.l},
        }

    def chord(self) -> tuple[float, float, float, float]:
        """``(theta, thetadot, px, pz)`` of the current state (see `chain.chord`)."""
        return chord(self.layout, self.data)

    def full_state(self) -> np.ndarray:
        """The state ``[q, v]`` named by ``state_names`` (the linearisation's coordinates)."""
        d = self.data
        return np.concatenate([d.qpos[self._qi], d.qvel[self._vi]])

    def _observe(self, t: float, f_applied: float, f_true: float) -> PlantState:
        d, lay = self.data, self.layout
        th, thd, _, _ = chord(lay, d)
        z = np.array([d.qpos[lay.slider_q], th, d.qvel[lay.slider_v], thd])
        return PlantState(
            t=t,
            z=z,
            f_measured=measured_force(lay, d, f_applied),
            f_true=f_true,
            contact=in_contact(lay, d),
            x=self.full_state(),
            base_moment=float(base_moment(lay, d.sensordata)),
            curvature=curvature(lay, d.sensordata),
        )

    @property
    def input_limits(self) -> tuple[float, float]:
        """The motor's force range (N), from its ``ctrlrange`` and ``gear`` in the MJCF."""
        return self.layout.u_range

    @property
    def timestep(self) -> float:
        """The compiled model's physics timestep (s)."""
        return float(self.model.opt.timestep)

    def check_scenario(self, scenario: Scenario) -> None:
        """Refuse a control period off the timestep grid, or a force the press cannot apply.

        A scenario that moves the tissue (respiration) needs the elastic rung.
        """
        if self.layout.elastic is None:
            refuse_moving_tissue(scenario, f"the {self.settings.tissue} rung")
        ts = self.timestep
        n = round(scenario.dt / ts)
        if n < 1 or abs(n * ts - scenario.dt) > 1e-9 * scenario.dt:
            raise ConfigError(
                f"control period {scenario.dt!r} s is not an integer multiple of the MuJoCo "
                f"timestep {ts!r} s"
            )
        lo, hi = self.layout.force_range
        if math.isinf(lo) and math.isinf(hi):
            return
        times = on_grid(ts, scenario.n_steps * n)  # every physics step's start, and the end
        f = scenario.force.values(times)

        def at(k: int, v: float) -> str:
            return f"scenario {scenario.name!r}: tissue force {v!r} N at t={float(times[k]):.4g} s"

        self.check_forces(f, at)

    def check_forces(
        self, forces: Sequence[float], what: Callable[[int, float], str] | None = None
    ) -> None:
        """Refuse a tissue force the press cannot apply (its ctrlrange in the MJCF).

        ``what(k, f)`` words the ``k``-th force ``f`` in the message (default "force f N").
        """
        lo, hi = self.layout.force_range
        f = np.asarray(forces, dtype=float)
        bad = np.flatnonzero(~((f >= lo) & (f <= hi)))
        if bad.size:
            k = int(bad[0])
            name = what(k, float(f[k])) if what else f"force {float(f[k]):g} N"
            where = (
                "the elastic tissue's law range (elastic_force_range in the MJCF: Sneddon's "
                "sphere fitted there)"
                if self.layout.elastic is not None
                else "the press actuator's range (tissue_press ctrlrange in the MJCF)"
            )
            raise ConfigError(f"{name} is outside [{lo:g}, {hi:g}] N, {where}")

    def reset(self, scenario: Scenario) -> PlantState:
        """Start ``scenario``: the chain bent to the initial chord angle, tissue preloaded."""
        self.check_scenario(scenario)
        m, d = self.model, self.data
        self._substeps = round(scenario.dt / self.timestep)
        self._scenario = scenario
        self._forces = ForceBatch([scenario.force])
        mujoco.mj_resetData(m, d)
        f0 = float(scenario.force(0.0))
        set_design_state(self.layout, m, d, scenario.initial_state, f0)
        self._warn0 = d.warning.number.copy()
        return self._observe(0.0, f0, f0)

    def step(self, u: float) -> PlantState:
        """Advance one control period with ``u`` (N) held; ``f`` held per physics step."""
        sc, u = self._begin_step(u)
        d, lay = self.data, self.layout
        d.ctrl[lay.motor] = u / lay.gear
        t1 = float(self._rows.advance(None, self._forces, self._substeps)[0])
        counts = d.warning.number
        if not np.array_equal(counts, self._warn0):
            name = mujoco.mjtWarning(int(np.flatnonzero(counts != self._warn0)[0])).name
            raise NumericalError(f"mujoco plant: MuJoCo warning {name} at t={t1:.4g}")
        if not all_finite(d.qpos):
            raise NumericalError(f"mujoco plant: state is not finite at t={t1:.4g}")
        f1 = float(sc.force(t1))
        return self._observe(t1, f1, f1)

    def keep_inputs(self, keep: bool = True) -> list[np.ndarray] | None:
        """From now on keep (or, ``keep=False``, stop keeping) each period's physics inputs.

        Returns the list they go to: each entry is one period's ``(1, substeps,
        ninput)`` (``chain.rollout_inputs`` replays them in one call; ``bench sim`` times
        the same run's physics that way).
        """
        self._rows.inputs = [] if keep else None
        return self._rows.inputs

    # --- What an optimiser on the plant itself needs (`vaisdc_mj.studies.designing.bound`) ---

    def snapshot(self) -> np.ndarray:
        """The plant's whole physics state, MuJoCo's ``mjSTATE_FULLPHYSICS``.

        The solver's warm start is included, so that `restore` then `step` repeats a run
        bit for bit.
        """
        m, d = self.model, self.data
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        out = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, out, spec)
        return out

    def restore(self, snap: np.ndarray) -> None:
        """Return to a `snapshot` of the running scenario (its sensors recomputed)."""
        m, d = self.model, self.data
        mujoco.mj_setState(m, d, snap, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(m, d)

    def period_jacobian(self, u: float, eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` of one control period from the current state: ``dx+ = A dx + B du``.

        ``x`` is `full_state` (the tissue's prescribed track left out), ``u`` held and the
        scenario's force per physics step, as `step` does. MuJoCo's own finite
        differences (``mjd_transitionFD``, forward, ``eps``) per physics step, chained;
        the state is left as it was.
        """
        m, d, lay = self.model, self.data, self.layout
        if self._scenario is None:
            raise RuntimeError("MujocoPlant.period_jacobian called before reset")
        snap = self.snapshot()
        nv, nx = m.nv, 2 * m.nv + m.na
        keep = np.concatenate([self._qi, nv + self._vi])
        lift = np.zeros((nx, keep.size))  # the reduced state into MuJoCo's (the rail's: none)
        lift[keep, np.arange(keep.size)] = 1.0
        h = self.timestep
        t = (round(float(d.time) / h) + np.arange(self._substeps)) * h
        f = self._scenario.force.values(np.append(t, t[-1] + h))
        moved = self._scenario.force.displacement(np.append(t, t[-1] + h))
        A_step, B_step = np.zeros((nx, nx)), np.zeros((nx, m.nu))
        A, B = np.eye(keep.size), np.zeros(keep.size)
        d.ctrl[lay.motor] = u / lay.gear
        for j in range(self._substeps):
            set_tissue_force(lay, d, float(f[j]), float(f[j + 1]), h, moved[j : j + 2])
            mujoco.mjd_transitionFD(m, d, eps, False, A_step, B_step, None, None)
            Aj = A_step[keep] @ lift
            A, B = Aj @ A, Aj @ B + B_step[keep, lay.motor] / lay.gear
            mujoco.mj_step(m, d)
        if lay.ideal:
            d.xfrc_applied[lay.tip, 2] = 0.0
        self.restore(snap)
        return A, B

    def design_jacobian(self, eps: float = 1e-7) -> np.ndarray:
        """``dz / dx`` (4, nx) at the current state.

        The observer's design state against `full_state`: theta and thetadot are the
        chord's, by central differences.
        """
        lay, d = self.layout, self.data
        x0 = self.full_state()
        n = self._qi.size
        G = np.zeros((4, x0.size))
        s_q = int(np.flatnonzero(self._qi == lay.slider_q)[0])
        G[0, s_q], G[2, n + int(np.flatnonzero(self._vi == lay.slider_v)[0])] = 1.0, 1.0
        q, v = d.qpos.copy(), d.qvel.copy()
        for i in range(x0.size):
            pair = []
            for sgn in (1.0, -1.0):
                qq, vv = q.copy(), v.copy()
                if i < n:
                    qq[self._qi[i]] += sgn * eps
                else:
                    vv[self._vi[i - n]] += sgn * eps
                pair.append(chord_rows(lay, qq, vv))
            G[1, i] = (pair[0][0] - pair[1][0]) / (2 * eps)
            G[3, i] = (pair[0][1] - pair[1][1]) / (2 * eps)
        return G
