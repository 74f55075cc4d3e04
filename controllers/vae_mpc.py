"""VAE-MPC: the trained decoder proposes the control sequence, the MPC refines it.

Modes (the paper's section 3.6, read three ways):

* ``warm``: the decoder's sequence at the prior mean, conditioned on the
  observation, clipped to the bounds, is OSQP's primal warm start (with the
  sparse QP, together with the states it predicts; the dual: the shifted
  previous one). A warm start of a
  convex QP solved to tolerance changes the time, not the answer.
* ``prior``: as ``warm``, and the cost adds ``lambda ||U - U_vae||^2``: the
  learned prior changes the QP, and so the answer.
* ``amortized``: the decoder's clipped sequence is applied without a QP: fast,
  with no optimality guarantee; for measurement only (status ``"amortized"``).

In ``warm`` and ``prior`` the QP always runs and the MPC's fallback applies.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from vaisdc_mj.controllers.base import (
    ControlInfo,
    Controller,
    Observation,
    check_bounds,
    check_state,
)
from vaisdc_mj.controllers.decoder import load_decoder
from vaisdc_mj.controllers.mpc import MPC, MPCSettings
from vaisdc_mj.model.design import DesignModel, design_model
from vaisdc_mj.model.errors import ConfigError, check_choice, check_positive
from vaisdc_mj.model.params import U_MAX, ModelParams

__all__ = ["VAEMPC", "VAEMPCSettings", "DEFAULT_CHECKPOINT"]

#: Where `vaisdc-mj train-vae` and the main job put the checkpoint by default.
DEFAULT_CHECKPOINT = "results/vae/vae.ckpt"


@dataclass(frozen=True)
class VAEMPCSettings:
    """Settings of VAE-MPC.

    Attributes:
        checkpoint: Path of the trained VAE (``vaisdc-mj train-vae``).
        mode: ``"warm"`` (the decoder's sequence as the primal warm start, the
            shifted previous duals beside it), ``"warm-dual"`` (the sequence and the duals
            it implies: OSQP starts at a primal-dual pair, DAQP at the working set of the
            bounds the sequence touches), ``"prior"`` or ``"amortized"``.
        prior_weight: ``lambda`` of the ``prior`` mode, > 0.
        horizon: MPC prediction horizon (must match the VAE's sequence length).
        eps_abs: OSQP absolute tolerance.
        eps_rel: OSQP relative tolerance.
        check_termination: OSQP termination-check interval.
        max_iter: Solver iteration limit.
        solver: The MPC's QP solver (None: its default, DAQP); see `MPCSettings.solver`.
        u_min: Lower input bound (N).
        u_max: Upper input bound (N).
    """

    checkpoint: str = DEFAULT_CHECKPOINT
    mode: str = "warm"
    prior_weight: float = 1.0
    horizon: int = 10
    eps_abs: float = 1e-5
    eps_rel: float = 1e-5
    check_termination: int = 5
    max_iter: int = 4000
    u_min: float = -U_MAX
    u_max: float = U_MAX
    solver: str | None = None

    def __post_init__(self) -> None:
        check_choice("vae_mpc.mode", self.mode, ("warm", "warm-dual", "prior", "amortized"))
        if self.solver is not None:
            check_choice("vae_mpc.solver", self.solver, ("osqp", "daqp"))
        check_positive("vae_mpc.prior_weight", self.prior_weight)
        check_bounds(self.u_min, self.u_max, "vae_mpc")

    def mpc_settings(self) -> MPCSettings:
        """The settings of the MPC underneath (same weights and terminal cost as ``mpc``)."""
        return MPCSettings(
            horizon=self.horizon,
            eps_abs=self.eps_abs,
            eps_rel=self.eps_rel,
            check_termination=self.check_termination,
            max_iter=self.max_iter,
            u_min=self.u_min,
            u_max=self.u_max,
            warm_start="previous",  # the solver keeps warm starting on; each step sets its own
            solver=self.solver,
        )


class VAEMPC(Controller):
    """VAE-MPC (see the module docstring).

    Args:
        model: The design model (`DesignModel`; `ModelParams` are taken as the paper's).
        dt: Control period (s).
        settings: VAE-MPC settings.
    """

    def __init__(
        self, model: DesignModel | ModelParams, dt: float, settings: VAEMPCSettings | None = None
    ):
        self.design = design_model(model)
        self.dt = check_positive("dt", dt)
        self.settings = s = settings or VAEMPCSettings()
        self.decoder = load_decoder(s.checkpoint)
        n_u = self.decoder.n_u
        if n_u != s.horizon:
            raise ConfigError(
                f"the VAE proposes {n_u} inputs; vae_mpc.horizon={s.horizon} must match"
            )
        weight = s.prior_weight if s.mode == "prior" else 0.0
        self.mpc = MPC(self.design, dt, s.mpc_settings(), prior_weight=weight)
        self.mpc.record_solution = True
        self.reset()

    def reset(self) -> None:
        """Reset the MPC and the force-rate memory."""
        self.mpc.reset()
        self._f_prev: float | None = None

    def __call__(self, obs: Observation) -> tuple[float, ControlInfo]:
        """Propose with the decoder, then (warm, prior) refine with the QP."""
        s, mpc = self.settings, self.mpc
        if s.mode == "amortized":
            z = check_state(obs.z, obs.t)
            f = self._finite_force(obs)
            t0 = time.perf_counter()
        else:  # the QP's data first (it checks the observation); the clock runs from here
            z, f, t0 = mpc._prepare(obs)
        fdot = 0.0 if self._f_prev is None else (f - self._f_prev) / self.dt
        self._f_prev = f
        c = np.array([z[0], z[1], z[2], z[3], f, fdot])
        U = np.minimum(np.maximum(self.decoder(c), s.u_min), s.u_max)
        if s.mode == "amortized":
            return float(U[0]), ControlInfo(time.perf_counter() - t0, 0, "amortized", "", U)
        if s.mode == "prior":
            mpc.set_prior(U)
        own = "zero" if mpc.settings.backend == "daqp" else "shifted"  # DAQP: U's working set
        mpc.warm_start_sequence(z, U, "implied" if s.mode == "warm-dual" else own)
        return mpc._solve(z, f, t0)
