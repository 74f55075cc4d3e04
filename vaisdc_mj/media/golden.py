"""A fixed frame for golden-image tests: ``python -m vaisdc_mj.media.golden OUT.png``.

The scene is fixed (N = 5, theta = 0.2 rad, tissue pressing with 2 N, no
simulation), rendered at 160x120 from the ``side`` camera with the force
arrow, by the backend in ``MUJOCO_GL``. Run it in its own process per backend.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

__all__ = ["golden_frame"]


def golden_frame(width: int = 160, height: int = 120) -> np.ndarray:
    """The golden frame as (H, W, 3) uint8."""
    import mujoco

    from vaisdc_mj.media.render import force_arrow
    from vaisdc_mj.sim.plants.mujoco_model import ChainSettings
    from vaisdc_mj.sim.plants.mujoco_plant import MujocoPlant
    from vaisdc_mj.sim.scenarios import ConstantForce, Scenario

    plant = MujocoPlant(ChainSettings(segments=5))
    plant.reset(
        Scenario(force=ConstantForce(2.0), initial_state=(0.0, 0.2, 0.0, 0.0), duration=1.0)
    )
    m, d = plant.model, plant.data
    with mujoco.Renderer(m, height, width) as r:
        r.update_scene(d, camera="side")
        force_arrow(r.scene, d.xpos[plant.layout.tip].copy(), 2.0, 2.0)
        return r.render().copy()


def main(argv: list[str]) -> int:
    """Write the golden frame to ``argv[0]``."""
    from PIL import Image

    import vaisdc_mj.sim.gl as gl

    backend, _ = gl.require_backend()
    Image.fromarray(golden_frame()).save(Path(argv[0]))
    print(backend)
    return 0


if __name__ == "__main__":
    import vaisdc_mj  # noqa: F401  (chooses the GL backend before mujoco is imported)

    sys.exit(main(sys.argv[1:]))
