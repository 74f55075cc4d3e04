"""Choosing the off-screen GL backend before MuJoCo or dm_control set one up.

``MUJOCO_GL`` must be set before ``mujoco``'s rendering or ``dm_control`` is
imported; dm_control imported with it unset tries GLFW, which needs a display.
"""

from __future__ import annotations

import os

from vaisdc_mj.errors import ConfigError

__all__ = ["BACKENDS", "ensure_backend"]

BACKENDS = ("egl", "osmesa")


def ensure_backend() -> str:
    """Return the backend in force: ``MUJOCO_GL`` when set (checked), else ``egl``."""
    value = os.environ.get("MUJOCO_GL")
    if value is None or value == "":
        os.environ["MUJOCO_GL"] = "egl"
        return "egl"
    if value not in BACKENDS:
        raise ConfigError(
            f"MUJOCO_GL={value!r} is not supported; expected one of: {', '.join(BACKENDS)}"
        )
    return value
