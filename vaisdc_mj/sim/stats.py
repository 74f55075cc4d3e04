"""Statistics for evaluation at scale: the aggregate metrics of rliable, with scipy.

Agarwal et al. (2021) recommend, for returns over many randomised episodes, the
interquartile mean (IQM: the mean of the middle 50%, robust to outliers yet
statistically efficient) with 95% percentile bootstrap confidence intervals,
the probability of improvement between two methods, and performance profiles.
With one task the stratified bootstrap is the plain bootstrap over episodes.
These are rliable's definitions, computed with `scipy.stats.bootstrap` (seeded:
the same seed gives the same intervals). rliable itself (1.2.0) installs beside
numpy 2, but its interval module does not import: it needs ``arch``, whose 7.2.0
fails at import under pandas 3 (a ``deprecate_kwarg`` TypeError), so it is not a
dependency here.

Example:
    >>> import numpy as np
    >>> from vaisdc_mj.sim.stats import iqm
    >>> float(iqm(np.arange(8.0)))  # the mean of 2, 3, 4, 5
    3.5
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy import stats

__all__ = ["iqm", "summary", "iqm_text", "probability_of_improvement", "performance_profile"]

#: Bootstrap resamples for every interval.
N_BOOT = 2000


def iqm(x: np.ndarray, axis: int = -1) -> float | np.ndarray:
    """Interquartile mean: the mean of the middle 50% (a 25% trimmed mean)."""
    return stats.trim_mean(np.asarray(x, dtype=float), 0.25, axis=axis)


def _ci(statistic: Callable, data: Sequence[np.ndarray], seed: int) -> list[float] | None:
    if min(len(d) for d in data) < 2:
        return None
    res = stats.bootstrap(
        tuple(data),
        statistic,
        n_resamples=N_BOOT,
        confidence_level=0.95,
        method="percentile",
        vectorized=True,
        paired=False,
        random_state=np.random.default_rng(seed),
    )
    lo, hi = res.confidence_interval
    return [float(lo), float(hi)]


def summary(x: Sequence[float], seed: int = 0) -> dict[str, Any]:
    """Mean, median, IQM (each with a 95% bootstrap interval), std, min, max, n."""
    a = np.asarray(x, dtype=float)
    out: dict[str, Any] = {
        "n": int(a.size),
        "std": float(a.std()),
        "min": float(a.min()),
        "max": float(a.max()),
    }
    for name, fn in (("mean", np.mean), ("median", np.median), ("iqm", iqm)):
        out[name] = float(fn(a))
        out[f"{name}_ci95"] = _ci(lambda s, axis=-1, fn=fn: fn(s, axis=axis), (a,), seed)
    return out


def iqm_text(st: dict[str, Any], fmt: str = ".3g") -> str:
    """A `summary`'s IQM with its interval, ``"iqm [lo, hi]"`` (no interval: the IQM alone).

    Example:
        >>> iqm_text({"iqm": 0.5, "iqm_ci95": [0.4, 0.6]})
        '0.5 [0.4, 0.6]'
    """
    c = st["iqm_ci95"]
    return format(st["iqm"], fmt) + ("" if c is None else f" [{c[0]:{fmt}}, {c[1]:{fmt}}]")


def _poi(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    # P(X > Y) + P(X = Y) / 2 over all pairs (the Mann-Whitney U statistic, normalised).
    x = np.moveaxis(np.asarray(x), axis, -1)[..., :, None]
    y = np.moveaxis(np.asarray(y), axis, -1)[..., None, :]
    return np.mean((x > y) + 0.5 * (x == y), axis=(-2, -1))


def probability_of_improvement(
    x: Sequence[float], y: Sequence[float], seed: int = 0
) -> dict[str, Any]:
    """``P(X > Y)`` of two methods' episode returns, with a 95% bootstrap interval."""
    a, b = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    return {"value": float(_poi(a, b)), "ci95": _ci(_poi, (a, b), seed)}


def performance_profile(
    returns: dict[str, Sequence[float]], taus: np.ndarray
) -> dict[str, list[float]]:
    """Per method, the fraction of episodes whose return exceeds each threshold ``tau``."""
    return {k: [float(np.mean(np.asarray(v) > t)) for t in taus] for k, v in returns.items()}
