"""The Kalman filter's noise identified from the plant's data: maximum likelihood.

A filter's process noise ``Qn`` (what the design model misses, per control period) and
measurement noise ``Rn`` are assumed (`controllers.kalman.KalmanSettings`). Here they are
fitted to a calibration run on the plant (a seed outside the evaluation's), recorded in
closed loop with the assumed filter: the filter is replayed, in its own mode (steady or
time-varying), on the run's readings, inputs and forces, and the scales ``q`` of the
assumed process std and ``r`` of the sensors' std are chosen to minimise the
innovations' negative log-likelihood

    sum_k log det S_k + nu_k' S_k^-1 nu_k,

``S_k`` the innovation covariance of the filter as it runs (the time-varying filter's
own; for steady gains the one they imply, `KalmanFilter.implied_innovation_cov`). For
the time-varying filter this is the exact likelihood (its innovations are independent);
the steady filter's innovations are correlated, so for it this is a quasi-likelihood,
of the filter that is evaluated. Two scales, not every entry of ``Qn``: the likelihood
of one run does not see the closed loop its filter leaves, and free entries ran to 0
(CHANGELOG). The fit is stored in the design model (``meta["noise"]``), where
``kalman.noise = "identified"`` reads it.

Example:
    >>> import numpy as np
    >>> from vaisdc_mj.model.design import PaperDesignModel
    >>> y, f, u = np.zeros((3, 2)), np.full(3, 2.0), np.zeros(3)
    >>> kf = replay_filter(PaperDesignModel(), 0.02, KalmanSettings(), y, f, u)
    >>> len(kf.log)
    2
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from vaisdc_mj.controllers.kalman import KalmanFilter, KalmanSettings, noise_key
from vaisdc_mj.model.design import DesignModel

__all__ = [
    "CALIBRATION_SEED",
    "SCALE_RANGE",
    "fit_noise",
    "innovation_nll",
    "replay_filter",
    "with_noise",
]

#: The calibration run's seed: outside the evaluation seeds of the studies (0, 1, ...).
CALIBRATION_SEED = 1000
#: The scales' search range (each of q and r, against the assumed values).
SCALE_RANGE = (1e-3, 1e3)


def replay_filter(
    model: DesignModel,
    dt: float,
    settings: KalmanSettings,
    y: np.ndarray,
    f: np.ndarray,
    u: np.ndarray,
) -> KalmanFilter:
    """The filter run on recorded data as the closed loop ran it; returned after the run.

    ``y`` (n, sensors) the readings of ``settings.sensors`` at the samples, ``f`` (n,) the
    measured forces, ``u`` (n,) the input applied after each sample: reset on sample 0,
    then at sample ``k`` the update with ``y[k]``, ``f[k]`` and ``u[k - 1]``.
    """
    kf = KalmanFilter(model, dt, settings)
    kf.reset(np.asarray(y[0], dtype=float), float(f[0]))
    for k in range(1, len(y)):
        kf.update(np.asarray(y[k], dtype=float), float(f[k]), float(u[k - 1]))
    return kf


def innovation_nll(kf: KalmanFilter) -> float:
    """The innovations' negative log-likelihood (without the constant) under the filter's S_k."""
    nu = np.array([v for _, v in kf.log])
    S, _ = kf.innovation_covariances()  # (a replay updates with every sensor)
    _, logdet = np.linalg.slogdet(S)
    return float(np.sum(logdet) + np.einsum("ki,kij,kj->", nu, np.linalg.inv(S), nu))


def _scaled(base: KalmanSettings, q: float, r: float) -> KalmanSettings:
    import dataclasses

    return dataclasses.replace(
        base,
        noise="assumed",
        process_std=tuple(q * v for v in base.process_std),
        measurement_std=tuple(r * v for v in base.measurement_std),
    )


def fit_noise(
    model: DesignModel,
    dt: float,
    base: KalmanSettings,
    y: np.ndarray,
    f: np.ndarray,
    u: np.ndarray,
) -> dict[str, Any]:
    """The noise of ``base``'s filter fitted to recorded data (maximum likelihood of two scales).

    Args:
        model: The design model the filter runs on.
        dt: The control period (s).
        base: The assumed filter (its sensors, its noise: the scales' reference).
        y: Readings of ``base.sensors`` per sample (n, sensors).
        f: Measured force per sample (n,).
        u: Input applied after each sample (n,).

    Returns:
        ``sensors``, the fitted ``process_std`` and ``measurement_std``, the scales ``q``
        and ``r`` against ``base``, the likelihood at the fit and at the assumed noise
        (``nll``, ``nll_assumed``), the evaluations, and ``at_range_end`` (a scale at
        `SCALE_RANGE`'s end: the optimum may lie beyond).
    """
    from scipy.optimize import minimize

    lo, hi = np.log(SCALE_RANGE)

    def cost(p: np.ndarray) -> float:
        q, r = np.exp(np.clip(p, lo, hi))
        return innovation_nll(replay_filter(model, dt, _scaled(base, q, r), y, f, u))

    res = minimize(
        cost,
        np.zeros(2),
        method="Nelder-Mead",
        options={
            "xatol": 0.01,
            "fatol": 0.05,
            "initial_simplex": [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
        },
    )
    p = np.clip(res.x, lo, hi)
    q, r = (float(v) for v in np.exp(p))
    fitted = _scaled(base, q, r)
    return {
        "sensors": list(base.sensors),
        "process_std": list(fitted.process_std),
        "measurement_std": list(fitted.measurement_std),
        "q": q,
        "r": r,
        "nll": float(res.fun),
        "nll_assumed": cost(np.zeros(2)),
        "evaluations": int(res.nfev),
        "at_range_end": bool(np.isclose(p[:, None], [lo, hi]).any()),
    }


def with_noise(model: DesignModel, fits: Sequence[dict[str, Any]], source: dict[str, Any]):
    """A copy of the tabulated ``model`` whose ``meta["noise"]`` holds ``fits`` per sensor set.

    ``source``: how the fits were made (the calibration run's plant, scenario and seed).
    """
    import dataclasses

    sets = {noise_key(tuple(fit["sensors"])): fit for fit in fits}
    noise = {
        "method": "maximum likelihood of the steady filter's innovations over the scales "
        "of the assumed process and measurement std",
        **source,
        "sets": sets,
    }
    return dataclasses.replace(model, meta={**model.meta, "noise": noise})
