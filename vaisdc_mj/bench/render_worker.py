"""Worker of ``vaisdc-mj bench render``: one backend per process (``MUJOCO_GL`` set by the caller).

Prints one JSON object: frames per second of a single panel at 320x240 and
640x480 (``update_scene`` + ``render``, the N = 10 scene), and the wall time of
a 10 s, 30 fps, three-panel clip (simulate, render, compose, encode).
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path


def main() -> int:
    """Run the measurements and print them as JSON."""
    import vaisdc_mj.sim.gl as gl

    backend, _ = gl.require_backend()
    import mujoco
    import numpy as np

    from vaisdc_mj.controllers import make_controller
    from vaisdc_mj.media.render import RenderSettings, record, render_frames, write_video
    from vaisdc_mj.sim.plants.mujoco_model import ChainSettings
    from vaisdc_mj.sim.plants.mujoco_plant import MujocoPlant
    from vaisdc_mj.sim.scenarios import get_scenario

    plant = MujocoPlant(ChainSettings(segments=10))
    m, d = plant.model, plant.data
    mujoco.mj_forward(m, d)
    fps = {}
    for w, h in ((320, 240), (640, 480)):
        with mujoco.Renderer(m, h, w) as r:
            r.update_scene(d, camera="side")
            r.render()
            rates = []
            for _ in range(3):
                t0 = time.perf_counter()
                for _ in range(30):
                    r.update_scene(d, camera="side")
                    r.render()
                rates.append(30 / (time.perf_counter() - t0))
        fps[f"{w}x{h}"] = float(np.median(rates))
    sc = get_scenario("runout")
    t0 = time.perf_counter()
    clip_plant = MujocoPlant(ChainSettings(segments=1))
    recs = [
        record(clip_plant, make_controller(n, clip_plant.design_model, sc.dt), sc)
        for n in ("pid", "lqr", "mpc")
    ]
    frames = render_frames(clip_plant.model, recs, RenderSettings(fps=30.0, duration=10.0))
    with tempfile.TemporaryDirectory() as tmp:
        write_video(frames, Path(tmp) / "clip.mp4", 30.0)
    wall = time.perf_counter() - t0
    out = {"backend": backend, "fps": fps, "clip_10s_30fps_3panel_wall_s": wall}
    out.update(clip_frames=len(frames), clip_size=list(frames[0].shape[:2]))
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    import vaisdc_mj  # noqa: F401

    sys.exit(main())
