"""vaisdc-mj: a MuJoCo physics-validation testbed for the VAI-SDC controller."""

from vaisdc_mj import gl as _gl

# Before anything imports mujoco: it picks its GL context class from MUJOCO_GL.
_gl.configure()

__version__ = "0.1.0"
