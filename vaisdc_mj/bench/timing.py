"""What the benchmarks share: a timing sample's summary."""

from __future__ import annotations

import numpy as np

__all__ = ["summary_us"]


def summary_us(samples: list[float]) -> dict[str, float]:
    """Median and 99th percentile (microseconds) and count of timings given in seconds."""
    a = np.asarray(samples) * 1e6
    return {
        "median_us": float(np.median(a)),
        "p99_us": float(np.percentile(a, 99)),
        "n": int(a.size),
    }
