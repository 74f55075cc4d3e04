"""Identifying a 4-state design model of a plant from excited data.

Per force level, short open-loop bursts from small random initial deflections
are run on the plant with a seeded pseudo-random binary input (amplitude
``amplitude`` N, switching every control period with probability 1/2), and
the design state ``z = [x, theta, xdot, thetadot]`` is recorded at the control
period. A structured least-squares fit gives

    z+ = Ad z + Bd u,   Ad = [[1, a01, dt, a03], [0, a11, 0, a13],
                               [0, a21, 1,  a23], [0, a31, 0, a33]],

the structure of any plant whose dynamics do not depend on the base's position
or velocity (a free slider: translation and Galilean invariance), which is the
structure the MPC's kernels use. Each row's parameters get standard errors from
the least-squares covariance (95% intervals ``+- 1.96 s``); one burst in five is
held out, and the holdout's normalised residual ``||z+ - z+_hat|| / ||z+ - mean||``
(one step ahead, per row) is reported with the model. The result is a
`TabulatedDesignModel` (`vaisdc_mj.model.design`), written as a versioned file.

The effective-force form of the paper model is reported too: the force
``f_eff`` at which the paper's ``A(f)[3, 1]`` equals the identified model's
(from its matrix logarithm); below the chain's buckling load it is negative.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vaisdc_mj.model.design import PaperDesignModel, TabulatedDesignModel
from vaisdc_mj.model.errors import ConfigError, check_positive
from vaisdc_mj.sim.plants.base import Plant
from vaisdc_mj.sim.scenarios import ConstantForce, Scenario

__all__ = ["IdentifySettings", "identify", "fit_structured", "fit_output"]

#: Regressors of every row: theta, thetadot, u (x and xdot enter only kinematically).
_ROWS = ("x", "theta", "xdot", "thetadot")


@dataclass(frozen=True)
class IdentifySettings:
    """How the plant is excited and the model fitted.

    Attributes:
        forces: Force levels (N), increasing, > 0.
        bursts: Bursts per force level (one in five held out).
        burst_steps: Control periods per burst.
        amplitude: Input amplitude (N) of the binary excitation.
        theta0: Largest initial chord angle (rad) of a burst (uniform in +-theta0).
        dt: Control period (s).
        seed: Seed of the initial states and inputs.
    """

    forces: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0, 4.0, 5.0)
    bursts: int = 30
    burst_steps: int = 10
    amplitude: float = 0.3
    theta0: float = 0.01
    dt: float = 0.02
    seed: int = 0

    def __post_init__(self) -> None:
        fs = tuple(float(v) for v in self.forces)
        if (
            not fs
            or not all(f > 0 for f in fs)
            or any(b <= a for a, b in zip(fs, fs[1:], strict=False))
        ):
            raise ConfigError(
                f"identify forces {list(self.forces)!r}; expected increasing values > 0"
            )
        object.__setattr__(self, "forces", fs)
        for name in ("bursts", "burst_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < (5 if name == "bursts" else 2):
                raise ConfigError(
                    f"identify {name}={v!r}; expected an integer >= {5 if name == 'bursts' else 2}"
                )
        for name in ("amplitude", "theta0", "dt"):
            check_positive(f"identify {name}", getattr(self, name))


def _bursts(plant: Plant, f: float, s: IdentifySettings, rng: np.random.Generator):
    for _ in range(s.bursts):
        th0 = float(rng.uniform(-s.theta0, s.theta0))
        sc = Scenario(name="identify", force=ConstantForce(value=f), initial_state=(0.0, th0, 0.0, 0.0),
                      duration=s.burst_steps * s.dt, dt=s.dt)  # fmt: skip
        state = plant.reset(sc)
        Z, U, M = [state.z], [], [_moment(state)]
        u = float(rng.choice((-1.0, 1.0))) * s.amplitude
        for _ in range(s.burst_steps):
            if rng.random() < 0.5:
                u = -u
            state = plant.step(u)
            U.append(u)
            Z.append(state.z)
            M.append(_moment(state))
        yield np.array(Z), np.array(U), np.array(M)


def _moment(state: Any) -> float:
    return math.nan if state.base_moment is None else float(state.base_moment)


def fit_output(Z: np.ndarray, y: np.ndarray, Zt: np.ndarray, yt: np.ndarray) -> dict[str, Any]:
    """Least squares of a sensor's reading ``y = c1 theta + c3 thetadot`` (no x, xdot).

    The bending moment at the base depends on the tool's shape, not on where the base
    is or how fast it moves (translation and Galilean invariance, as `fit_structured`'s
    rows). Returns the row ``c`` (4,) and the holdout's normalised residual
    ``||yt - Zt c|| / ||yt - mean||`` on ``(Zt, yt)``.
    """
    X = Z[:, [1, 3]]
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    row = np.array([0.0, coef[0], 0.0, coef[1]])
    res = np.linalg.norm(yt - Zt @ row) / max(np.linalg.norm(yt - yt.mean()), 1e-300)
    return {"row": row, "holdout_normalised_residual": float(res)}


def fit_structured(Z0: np.ndarray, U: np.ndarray, Z1: np.ndarray, dt: float) -> dict[str, Any]:
    """Least squares of ``z+ = Ad z + Bd u`` with the structure of the module docstring.

    Returns ``Ad``, ``Bd`` and per row the parameters' standard errors.
    """
    X = np.column_stack([Z0[:, 1], Z0[:, 3], U])  # theta, thetadot, u
    known = np.zeros_like(Z1)
    known[:, 0] = Z0[:, 0] + dt * Z0[:, 2]  # x+ = x + dt xdot + (fitted)
    known[:, 2] = Z0[:, 2]  # xdot+ = xdot + (fitted)
    Ad, Bd = np.zeros((4, 4)), np.zeros(4)
    Ad[0, 0], Ad[0, 2], Ad[2, 2] = 1.0, dt, 1.0
    stderr = np.zeros((4, 3))
    XtX_inv = np.linalg.inv(X.T @ X)
    for r in range(4):
        y = Z1[:, r] - known[:, r]
        coef, *_ = np.linalg.lstsq(X, y, rcond=None)
        res = y - X @ coef
        dof = max(len(y) - 3, 1)
        stderr[r] = np.sqrt(np.maximum(np.diag(XtX_inv) * float(res @ res) / dof, 0.0))
        Ad[r, 1], Ad[r, 3], Bd[r] = coef
    return {"Ad": Ad, "Bd": Bd, "stderr": stderr}


def identify(
    make_plant: Callable[[], Plant],
    settings: IdentifySettings | None = None,
    meta: dict[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
) -> TabulatedDesignModel:
    """Excite plants from ``make_plant`` and fit the design model (see the module docstring)."""
    s = settings or IdentifySettings()
    rng = np.random.default_rng(s.seed)
    plant = make_plant()
    paper = PaperDesignModel(plant.design_params)
    Ads, Bds, fits, rows = [], [], [], []
    for f in s.forces:
        if progress:
            progress(f"identify: f = {f:g} N")
        data = list(_bursts(plant, f, s, rng))
        held = set(range(0, len(data), 5))
        train = [b for i, b in enumerate(data) if i not in held]
        test = [b for i, b in enumerate(data) if i in held]

        def stack(bursts):
            Z0 = np.concatenate([Z[:-1] for Z, _, _ in bursts])
            Z1 = np.concatenate([Z[1:] for Z, _, _ in bursts])
            return Z0, np.concatenate([U for _, U, _ in bursts]), Z1

        Z0, U, Z1 = stack(train)
        fit = fit_structured(Z0, U, Z1, s.dt)
        T0, TU, T1 = stack(test)
        pred = T0 @ fit["Ad"].T + np.outer(TU, fit["Bd"])
        nres = [float(np.linalg.norm(T1[:, r] - pred[:, r]) /
                      max(np.linalg.norm(T1[:, r] - T1[:, r].mean()), 1e-300)) for r in range(4)]  # fmt: skip
        model1 = TabulatedDesignModel(np.array([f]), fit["Ad"][None], fit["Bd"][None], s.dt)
        Ac, _ = model1.continuous(f)
        a_paper = paper.continuous(1.0)[0][3, 1]  # A[3,1] per newton
        poles = np.linalg.eigvals(Ac)
        poles = poles[np.abs(poles) > 1e-6]  # the base's free double integrator sits at 0
        fits.append({
            "force": f,
            "holdout_normalised_residual": dict(zip(_ROWS, nres, strict=True)),
            "parameters": {r: {"theta": [float(fit["Ad"][i, 1]), 1.96 * float(fit["stderr"][i, 0])],
                               "thetadot": [float(fit["Ad"][i, 3]), 1.96 * float(fit["stderr"][i, 1])],
                               "u": [float(fit["Bd"][i]), 1.96 * float(fit["stderr"][i, 2])]}
                           for i, r in enumerate(_ROWS)},
            "poles": sorted(([float(p.real), float(p.imag)] for p in poles), key=lambda v: -v[0]),
            "f_eff": float(Ac[3, 1] / a_paper),
        })  # fmt: skip
        Ads.append(fit["Ad"])
        Bds.append(fit["Bd"])
        # The base-moment sensor's output row, where the plant has the sensor.
        Zs = [np.concatenate([Z for Z, _, _ in b]) for b in (train, test)]
        Ms = [np.concatenate([M for _, _, M in b]) for b in (train, test)]
        if np.isfinite(Ms[0]).all() and np.isfinite(Ms[1]).all() and np.abs(Ms[0]).max() > 0:
            out = fit_output(Zs[0], Ms[0], Zs[1], Ms[1])
            rows.append(out["row"])
            fits[-1]["outputs"] = {"base-moment": {
                "row": out["row"].tolist(),
                "holdout_normalised_residual": out["holdout_normalised_residual"]}}  # fmt: skip
    info = {**(meta or {}), "settings": {k: getattr(s, k) for k in s.__dataclass_fields__},
            "fit": fits, "method": "structured least squares, one step ahead"}  # fmt: skip
    outputs = {"base-moment": np.array(rows)} if len(rows) == len(s.forces) else {}
    return TabulatedDesignModel(np.array(s.forces), np.array(Ads), np.array(Bds), s.dt,
                                "identified", meta=info, outputs=outputs)  # fmt: skip


def check_forces(values: Sequence[float]) -> tuple[float, ...]:
    """Force levels: one or more increasing numbers > 0."""
    return IdentifySettings(forces=tuple(values)).forces
