"""Choosing the off-screen GL backend, in one place, before MuJoCo is imported.

``import mujoco`` picks its GL context class from ``MUJOCO_GL``, and dm_control
imported with it unset tries GLFW, which needs a display. So `configure` runs
when ``vaisdc_mj`` is imported: it honours ``MUJOCO_GL`` when set (``egl`` or
``osmesa``; anything else is reported as a clear error when rendering is
asked for) and otherwise picks the first backend whose library loads, EGL
first, then OSMesa. It never opens a window.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

from vaisdc_mj.model.errors import ConfigError

__all__ = [
    "BACKENDS",
    "configure",
    "require_backend",
    "check_environment",
    "backend_available",
    "subprocess_env",
    "PACKAGES",
]

BACKENDS = ("egl", "osmesa")
_LIBRARIES = {
    "egl": ("libEGL.so.1", "EGL"),
    "osmesa": ("libOSMesa.so.8", "libOSMesa.so.6", "OSMesa"),
}
#: What to install (Debian/Ubuntu) for each backend.
PACKAGES = {"egl": "libegl1 and Mesa (libegl-mesa0, libgl1-mesa-dri)", "osmesa": "libosmesa6"}

_state: dict[str, str | bool | None] = {
    "backend": None,
    "auto": False,
    "error": None,
    "invalid": False,
}


def backend_available(name: str) -> bool:
    """Whether the shared library of backend ``name`` can be loaded."""
    for lib in _LIBRARIES[name]:
        path = lib if lib.startswith("lib") else ctypes.util.find_library(lib)
        if not path:
            continue
        try:
            ctypes.CDLL(path)
            return True
        except OSError:
            continue
    return False


def configure() -> str | None:
    """Set ``MUJOCO_GL`` if it is unset; return the backend in force (None: none found)."""
    if _state["backend"] is not None or _state["error"] is not None:
        return _state["backend"]  # type: ignore[return-value]
    value = os.environ.get("MUJOCO_GL", "").strip().lower()
    pyopengl = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower()
    if value:
        if value in BACKENDS and pyopengl and pyopengl != value:
            _state["error"] = (
                f"PYOPENGL_PLATFORM={pyopengl!r} conflicts with MUJOCO_GL={value!r}; "
                "unset PYOPENGL_PLATFORM or make them the same"
            )
            _state["invalid"] = True
        elif value in BACKENDS:
            _state["backend"] = value
        else:
            _state["error"] = (
                f"MUJOCO_GL={os.environ['MUJOCO_GL']!r} is not an off-screen backend; "
                f"expected one of: {', '.join(BACKENDS)}"
            )
            _state["invalid"] = True
            # mujoco raises at import on a value it does not know: keep it importable, so
            # that the error above is what the user sees (`check_environment`).
            os.environ["MUJOCO_GL"] = "disable"
        return _state["backend"]  # type: ignore[return-value]
    for name in BACKENDS:
        if pyopengl and pyopengl != name:
            continue
        if backend_available(name):
            os.environ["MUJOCO_GL"] = name
            _state["backend"], _state["auto"] = name, True
            return name
    _state["error"] = "no off-screen GL backend found: install " + " or ".join(
        f"{PACKAGES[b]} (for {b})" for b in BACKENDS
    )
    # Keep mujoco and dm_control from reaching for GLFW.
    os.environ["MUJOCO_GL"] = "disable"
    return None


def subprocess_env(backend: str) -> dict[str, str]:
    """The environment for a child process that must render with ``backend``."""
    env = {**os.environ, "MUJOCO_GL": backend}
    env.pop("PYOPENGL_PLATFORM", None)  # mujoco sets it to its own backend on import
    return env


def check_environment() -> None:
    """Raise the one-line `ConfigError` if ``MUJOCO_GL`` or ``PYOPENGL_PLATFORM`` is invalid.

    A machine without any GL library passes: only rendering needs one (`require_backend`).
    """
    configure()
    if _state["invalid"]:
        raise ConfigError(str(_state["error"]))


def require_backend() -> tuple[str, bool]:
    """Return ``(backend, auto_selected)`` or raise the one-line `ConfigError`."""
    configure()
    if _state["error"]:
        raise ConfigError(str(_state["error"]))
    return str(_state["backend"]), bool(_state["auto"])
