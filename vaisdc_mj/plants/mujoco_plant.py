"""The MuJoCo plant: the soft-tool chain behind the same interface as the paper plant.

One control period is several physics steps with the input held; the tissue
force is held over each physics step (``f`` at the step's start), the same
discretisation the paper plant uses with ``force_sampling="substep"``
(physics-notes.md). The observer maps MuJoCo's state to the design state
``[x, theta, xdot, thetadot]`` with theta the base-to-tip chord angle, and the
measured force is the tip-tissue contact's normal force (the ``tissue_force``
touch sensor); in ``ideal`` mode it is the applied ``f``. Design values
(``M``, ``m``, ``l``) are read from the compiled model.
"""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any

import mujoco
import numpy as np
from scipy.optimize import brentq

from vaisdc_mj.errors import ConfigError, NumericalError
from vaisdc_mj.params import ModelParams
from vaisdc_mj.plants.base import Plant, PlantState
from vaisdc_mj.plants.mujoco_model import ChainModel, ChainSettings, build_model, describe_chain
from vaisdc_mj.scenarios import Scenario

__all__ = ["MujocoPlant"]


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(model, kind, name)
    if i < 0:
        raise ConfigError(f"MuJoCo model has no {kind.name[6:].lower()} named {name!r}")
    return i


class MujocoPlant(Plant):
    """The soft-tool chain in MuJoCo (see the module docstring).

    Args:
        settings: Which chain to build (segments, tissue mode, overrides).
    """

    kind = "mujoco"

    def __init__(self, settings: ChainSettings | None = None) -> None:
        self.settings = settings or ChainSettings()
        self.chain: ChainModel = build_model(self.settings)
        m = self.model = self.chain.model
        self.data = mujoco.MjData(m)
        self.ideal = self.settings.tissue == "ideal"
        J, B = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_BODY
        A = mujoco.mjtObj.mjOBJ_ACTUATOR
        N = self.chain.segments
        self._slider_q = m.jnt_qposadr[_id(m, J, "slider")]
        self._slider_v = m.jnt_dofadr[_id(m, J, "slider")]
        hinges = [_id(m, J, f"hinge_{i}") for i in range(1, N + 1)]
        self._hq = np.array([m.jnt_qposadr[j] for j in hinges])
        self._hv = np.array([m.jnt_dofadr[j] for j in hinges])
        self._motor = _id(m, A, "motor")
        self._gear = float(m.actuator_gear[self._motor, 0])
        self._tip = _id(m, B, "tip")
        self._lengths = self.chain.link_lengths.copy()
        if not self.ideal:
            self._press = _id(m, A, "tissue_press")
            self._press_gear = float(m.actuator_gear[self._press, 0])
            self._tissue_q = m.jnt_qposadr[_id(m, J, "tissue_slide")]
            self._tissue_v = m.jnt_dofadr[_id(m, J, "tissue_slide")]
            sensor = _id(m, mujoco.mjtObj.mjOBJ_SENSOR, "tissue_force")
            self._touch = m.sensor_adr[sensor]
            self._tissue_z0 = float(m.body_pos[_id(m, B, "tissue"), 2])
            self._tip_r = float(m.geom_size[_id(m, mujoco.mjtObj.mjOBJ_GEOM, "tip_geom"), 0])
            self._K = self.chain.values["tissue_stiffness"]
        self._params = self._design_params()
        self._scenario: Scenario | None = None
        self._k = 0
        self._substeps = 0

    # -- design values from the compiled model ------------------------------------------------
    def _design_params(self) -> ModelParams:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        mujoco.mj_kinematics(m, d)
        base = _id(m, mujoco.mjtObj.mjOBJ_BODY, "base")
        pivot = d.site_xpos[_id(m, mujoco.mjtObj.mjOBJ_SITE, "base_pivot")]
        tip = d.site_xpos[_id(m, mujoco.mjtObj.mjOBJ_SITE, "tip_site")]
        return ModelParams(
            M=float(m.body_mass[base]),
            m=float(m.body_mass[self._tip]),
            l=float(np.linalg.norm(tip - pivot)),
        )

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
            "params": {"M": p.M, "m": p.m, "l": p.l},
        }

    # -- observer ---------------------------------------------------------------------------
    def chord(self) -> tuple[float, float, float, float]:
        """Return ``(theta, thetadot, px, pz)``: chord angle, its rate, and the tip offset."""
        d = self.data
        phi = d.qpos[self._hq]
        ang = np.cumsum(phi)
        rate = np.cumsum(d.qvel[self._hv])
        L = self._lengths
        s, c = np.sin(ang), np.cos(ang)
        px, pz = float(L @ s), float(L @ c)
        vx, vz = float(L @ (c * rate)), float(-(L @ (s * rate)))
        r2 = px * px + pz * pz
        # atan2 wraps at pi; the length-weighted mean link angle is unwrapped and close.
        th = math.atan2(px, pz)
        ref = float(L @ ang) / float(L.sum())
        th += 2.0 * math.pi * round((ref - th) / (2.0 * math.pi))
        return th, (pz * vx - px * vz) / r2, px, pz

    def _tip_axial_velocity(self) -> float:
        d = self.data
        ang = np.cumsum(d.qpos[self._hq])
        rate = np.cumsum(d.qvel[self._hv])
        return float(-(self._lengths @ (np.sin(ang) * rate)))

    def _observe(self, t: float, f_true: float) -> PlantState:
        d = self.data
        th, thd, _, _ = self.chord()
        z = np.array([d.qpos[self._slider_q], th, d.qvel[self._slider_v], thd])
        fm = f_true if self.ideal else float(d.sensordata[self._touch])
        return PlantState(t=t, z=z, f_measured=fm, f_true=f_true)

    # -- reset and step ---------------------------------------------------------------------
    def _shape(self) -> np.ndarray:
        """Relative hinge rotations of the static lateral-tip-load shape (sum 1)."""
        k = self.chain.stiffness
        if k[0] == 0 or self.chain.segments == 1:
            w = np.zeros(self.chain.segments)
            w[0] = 1.0
            return w
        l = self._params.l
        w = (l - self.chain.hinge_positions) / k
        return w / w.sum()

    def reset(self, scenario: Scenario) -> PlantState:
        """Start ``scenario``: the chain bent to the initial chord angle, tissue preloaded."""
        m, d = self.model, self.data
        ts = float(m.opt.timestep)
        n = round(scenario.dt / ts)
        if n < 1 or abs(n * ts - scenario.dt) > 1e-9 * scenario.dt:
            raise ConfigError(
                f"control period {scenario.dt!r} s is not an integer multiple of the MuJoCo "
                f"timestep {ts!r} s"
            )
        self._substeps = n
        self._scenario = scenario
        self._k = 0
        mujoco.mj_resetData(m, d)
        x0, th0, xd0, thd0 = scenario.initial_state
        d.qpos[self._slider_q] = x0
        d.qvel[self._slider_v] = xd0
        w = self._shape()
        if th0 != 0.0:

            def err(a: float) -> float:
                d.qpos[self._hq] = a * w
                return self.chord()[0] - th0

            span = 4.0 * abs(th0) + 0.5
            a = brentq(err, -span, span, xtol=1e-14)
            d.qpos[self._hq] = a * w
        # The chord rate is linear in the hinge rates: scale the shape to match it.
        d.qvel[self._hv] = w
        unit = self.chord()[1]
        d.qvel[self._hv] = w * (thd0 / unit if unit != 0 else 0.0)
        f0 = float(scenario.force(0.0))
        if not self.ideal:
            # Tissue preloaded with f(0), moving with the tip along the axis.
            mujoco.mj_kinematics(m, d)
            touch_q = float(d.xpos[self._tip, 2]) + self._tip_r - self._tissue_z0
            d.qvel[self._tissue_v] = self._tip_axial_velocity()
            d.ctrl[self._press] = -f0 / self._press_gear
            if f0 > 0:
                # The penetration whose contact force is f(0): f0 / K for a straight tool,
                # found exactly for a bent one (the tip then moves along the axis too).
                def excess(pen: float) -> float:
                    d.qpos[self._tissue_q] = touch_q - pen
                    mujoco.mj_forward(m, d)
                    return float(d.sensordata[self._touch]) - f0

                hi = 2.0 * f0 / self._K
                while excess(hi) < 0 and hi < 1.0:
                    hi *= 2.0
                d.qpos[self._tissue_q] = touch_q - brentq(excess, 1e-12, hi, xtol=1e-12)
            else:
                d.qpos[self._tissue_q] = touch_q
        mujoco.mj_forward(m, d)
        self._warn0 = [d.warning[i].number for i in range(len(d.warning))]
        # After mj_forward the touch sensor reads the preloaded contact.
        return self._observe(0.0, f0)

    def step(self, u: float) -> PlantState:
        """Advance one control period with ``u`` (N) held; ``f`` held per physics step."""
        sc = self._scenario
        if sc is None:
            raise RuntimeError("MujocoPlant.step called before reset")
        u = float(u)
        if not math.isfinite(u):
            raise NumericalError(f"mujoco plant: input u={u!r} is not finite")
        m, d = self.model, self.data
        d.ctrl[self._motor] = u / self._gear
        n = self._substeps
        ts = sc.dt / n
        t0 = self._k * sc.dt
        force = sc.force
        if self.ideal:
            xfrc = d.xfrc_applied[self._tip]
            for j in range(n):
                xfrc[2] = -force(t0 + j * ts)
                mujoco.mj_step(m, d)
            xfrc[2] = 0.0
        else:
            ctrl = d.ctrl
            for j in range(n):
                # The press's gear is -1 (it pushes towards the base): ctrl = f.
                ctrl[self._press] = -force(t0 + j * ts) / self._press_gear
                mujoco.mj_step(m, d)
        self._k += 1
        t1 = self._k * sc.dt
        for i in range(len(d.warning)):
            if d.warning[i].number != self._warn0[i]:
                name = mujoco.mjtWarning(i).name
                raise NumericalError(f"mujoco plant: MuJoCo warning {name} at t={t1:.4g}")
        if not np.all(np.isfinite(d.qpos)):
            raise NumericalError(f"mujoco plant: state is not finite at t={t1:.4g}")
        return self._observe(t1, float(force(t1)))
