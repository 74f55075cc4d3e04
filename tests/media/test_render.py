"""Rendering: golden frames per backend, determinism, the video writer and its errors.

Each backend renders in its own process (MUJOCO_GL is fixed when mujoco is imported).
"""

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vaisdc_mj.cli import main
from vaisdc_mj.sim import gl

DATA = Path(__file__).resolve().parents[1] / "data"
RMS_TOLERANCE = 3.0  # on the 0-255 scale


def _run(args, backend, **kw):
    env = gl.subprocess_env(backend)
    return subprocess.run([sys.executable, *args], env=env, capture_output=True, text=True, **kw)


@pytest.mark.gl
@pytest.mark.parametrize("backend", gl.BACKENDS)
def test_golden_frame(backend, tmp_path):
    if not gl.backend_available(backend):
        pytest.fail(f"{backend} is not installed here: install {gl.PACKAGES[backend]}")
    from PIL import Image

    out = tmp_path / f"golden_{backend}.png"
    r = _run(["-m", "vaisdc_mj.media.golden", str(out)], backend)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == backend
    got = np.asarray(Image.open(out)).astype(float)
    ref = np.asarray(Image.open(DATA / f"golden_{backend}.png")).astype(float)
    assert got.shape == ref.shape
    rms = float(np.sqrt(np.mean((got - ref) ** 2)))
    assert rms <= RMS_TOLERANCE, f"RMS {rms:.2f} > {RMS_TOLERANCE}; rendered image kept at {out}"


@pytest.mark.gl
def test_same_seed_same_frames(tmp_path):
    from vaisdc_mj.controllers import make_controller
    from vaisdc_mj.media.render import RenderSettings, record, render_frames
    from vaisdc_mj.sim.plants.mujoco_model import ChainSettings
    from vaisdc_mj.sim.plants.mujoco_plant import MujocoPlant
    from vaisdc_mj.sim.scenarios import Scenario, get_scenario

    sc = get_scenario("runout", seed=4)
    sc = Scenario(force=sc.force, initial_state=sc.initial_state, duration=1.0)
    settings = RenderSettings(width=96, height=72, fps=10, chart_height=40)

    def digest():
        plant = MujocoPlant(ChainSettings(segments=3))
        recs = [
            record(plant, make_controller(n, plant.design_model, sc.dt), sc) for n in ("pid", "mpc")
        ]
        frames = render_frames(plant.model, recs, settings)
        assert len(frames) == 10 and frames[0].shape == (72 + 40, 192, 3)
        return [hashlib.sha256(f.tobytes()).hexdigest() for f in frames]

    a, b = digest(), digest()
    assert a == b
    assert len(set(a)) > 1  # the frames change


@pytest.mark.gl
def test_render_cli_writes_a_checked_video(tmp_path, capsys):
    out = tmp_path / "clip.mp4"
    preview = tmp_path / "preview.png"
    args = [
        "render",
        "--scenario",
        "linear",
        "--controllers",
        "pid,lqr,mpc",
        "--segments",
        "2",
        "--duration",
        "1.0",
        "--width",
        "120",
        "--height",
        "90",
        "--fps",
        "12",
        "--out",
        str(out),
        "--preview",
        str(preview),
    ]
    assert main(args) == 0
    assert (
        main(
            [
                "check-video",
                str(out),
                "--frames",
                "12",
                "--width",
                "360",
                "--height",
                "230",
                "--fps",
                "12",
            ]
        )
        == 0
    )
    # The sidecar gives the expected frames, size and rate (the composite's, not a panel's).
    assert main(["check-video", str(out)]) == 0
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["video"] == {"frames": 12, "width": 360, "height": 230, "fps": 12.0}
    out.with_suffix(".json").unlink()
    assert main(["check-video", str(out)]) == 2
    assert "--frames, --width, --height, --fps" in capsys.readouterr().err
    assert preview.stat().st_size > 1000
    assert not list(tmp_path.glob(".*partial*"))
    # A wrong expectation is caught.
    assert (
        main(
            [
                "check-video",
                str(out),
                "--frames",
                "13",
                "--width",
                "360",
                "--height",
                "230",
                "--fps",
                "12",
            ]
        )
        == 2
    )


@pytest.mark.parametrize(
    "args, word",
    [
        (["--width", "4000"], "offscreen buffer"),
        (["--fps", "0"], "fps"),
        (["--fps", "-5"], "fps"),
        (["--camera", "top"], "unknown camera"),
        (["--plant", "paper"], "plant 'paper' lacks it"),
        (["--out", "clip.avi"], "must end in .mp4"),
        (["--controllers", "pid,xyz"], "unknown controller"),
    ],
)
def test_render_errors(capsys, tmp_path, args, word):
    argv = ["render", "--duration", "0.2", "--out", str(tmp_path / "c.mp4"), *args]
    assert main(argv) == 2
    err = [x for x in capsys.readouterr().err.splitlines() if not x.startswith("[vaisdc-mj]")]
    assert len(err) == 1 and word in err[0], err
    assert not list(tmp_path.iterdir())  # no partial file left behind


def test_unwritable_output_path(capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["render", "--duration", "0.2", "--out", str(blocker / "c.mp4")]) == 2
    assert "not writable" in capsys.readouterr().err


def test_unknown_backend_is_a_clear_error(tmp_path):
    r = _run(
        ["-m", "vaisdc_mj", "render", "--duration", "0.2", "--out", str(tmp_path / "c.mp4")], "glfw"
    )
    assert r.returncode == 2
    assert "MUJOCO_GL='glfw' is not an off-screen backend" in r.stderr
    assert "Traceback" not in r.stderr and not list(tmp_path.iterdir())
