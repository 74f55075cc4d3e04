"""The simulation layer: scenarios, plants, the one closed loop, batches, the suite, metrics.

``import mujoco`` picks its GL context class from ``MUJOCO_GL`` (and dm_control,
imported with it unset, tries GLFW, which needs a display), so the off-screen
backend is chosen here, before any module of this layer imports MuJoCo.
"""

from vaisdc_mj.sim import gl as _gl

_gl.configure()
