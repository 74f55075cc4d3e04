"""Error types shared by the package.

Every error a user can cause (a bad value, a bad name, a malformed file) is a
`ConfigError`: a `ValueError` whose message is one line naming the bad value
and what is allowed. The CLI turns it into exit status 2 without a traceback.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # numpy is imported where it is used: the command line's parser needs none
    import numpy as np

__all__ = [
    "ConfigError",
    "NumericalError",
    "all_finite",
    "check_finite",
    "check_positive",
    "check_choice",
    "check_can_create",
]


class ConfigError(ValueError):
    """A user-supplied value is invalid; the message says which and what is allowed."""


class NumericalError(RuntimeError):
    """Numerical trouble (NaN, divergence, integrator failure) that ends a run."""


def all_finite(v: np.ndarray) -> bool:
    """Whether every entry of ``v`` is finite (one dot product; the exact test if it overflows)."""
    if math.isfinite(float(v @ v)):
        return True
    import numpy as np

    return bool(np.all(np.isfinite(v)))


def check_finite(name: str, value: float) -> float:
    """Return ``value`` as float, or raise `ConfigError` if it is not a finite number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}={value!r} is not a number; expected a finite float") from None
    if not math.isfinite(v):
        raise ConfigError(f"{name}={value!r} is not finite; expected a finite float")
    return v


def check_positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    """Return ``value`` as float, or raise if it is not finite and > 0 (>= 0 with allow_zero)."""
    v = check_finite(name, value)
    if v < 0 or (v == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{name}={value!r} is out of range; expected a finite value {bound}")
    return v


def check_can_create(path: Path, what: str = "output") -> Path:
    """Raise a one-line `ConfigError` unless a file could be created at ``path``; write nothing.

    ``path`` itself must not be a directory; its nearest existing ancestor must be a
    writable directory (the folders between are created later, by the writer).
    """
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{what} {str(path)!r} is a directory; expected a file path")
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ConfigError(f"{what} {str(path)!r} is not writable: {str(parent)!r} is a file")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(
            f"{what} {str(path)!r} is not writable: no write access to {str(parent)!r}"
        )
    # Access bits can say yes where the file system says no (/proc, a read-only mount):
    # a nameless file created and gone at once asks the file system itself.
    import tempfile

    try:
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as e:
        raise ConfigError(
            f"{what} {str(path)!r} is not writable: {str(parent)!r}: {e.strerror}"
        ) from None
    return path


def check_choice(name: str, value: str, allowed: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``allowed``, else raise `ConfigError` listing them."""
    allowed = tuple(allowed)
    if value not in allowed:
        raise ConfigError(f"unknown {name} {value!r}; expected one of: {', '.join(allowed)}")
    return value
