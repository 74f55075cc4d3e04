"""Benchmark ``vaisdc-mj bench render``.

Frames per second and a clip's wall time per GL backend, each backend in its own process
(`vaisdc_mj.bench.render_worker`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from vaisdc_mj.model.provenance import environment

RENDER_TARGETS = {"fps_640x480_egl_min": 60.0, "clip_10s_30fps_3panel_max_s": 30.0}


def bench_render(
    *, repeats: int = 1, progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Render benchmark, each backend in its own process (see `vaisdc_mj.bench.render_worker`)."""
    import json
    import subprocess
    import sys

    from vaisdc_mj.sim import gl

    say = progress or (lambda _m: None)
    results: dict[str, Any] = {}
    for backend in gl.BACKENDS:
        if not gl.backend_available(backend):
            results[backend] = {"available": False, "install": gl.PACKAGES[backend]}
            continue
        say(f"backend {backend}")
        env = gl.subprocess_env(backend)
        r = subprocess.run(
            [sys.executable, "-m", "vaisdc_mj.bench.render_worker"],
            env=env,
            capture_output=True,
            text=True,
        )
        if r.returncode != 0:
            results[backend] = {"available": True, "error": r.stderr.strip().splitlines()[-1:]}
            continue
        results[backend] = {"available": True, **json.loads(r.stdout.strip().splitlines()[-1])}
    egl = results.get("egl", {})
    met = {
        "fps_640x480_egl_min": egl.get("fps", {}).get("640x480", 0.0)
        >= RENDER_TARGETS["fps_640x480_egl_min"],
        "clip_10s_30fps_3panel_max_s": egl.get("clip_10s_30fps_3panel_wall_s", 1e9)
        <= RENDER_TARGETS["clip_10s_30fps_3panel_max_s"],
    }
    return {
        "benchmark": "render",
        "results": results,
        "targets": RENDER_TARGETS,
        "met": met,
        **environment(),
    }
