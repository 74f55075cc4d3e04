"""Headless videos of disturbance rejection on the MuJoCo plant.

Several controllers run the same scenario on the same chain; each gets a panel
(rendered off-screen by MuJoCo), labelled, with an overlay of time, deflection
angle, input and tissue force, and an arrow in the scene for the force on the
tip. A strip chart of theta for every controller runs under the panels. Frames
are sampled from the recorded run at the video's own rate (decoupled from the
physics and control rates), composed with Pillow and written by mediapy with
imageio-ffmpeg's ffmpeg. Same seed and same backend: identical frames.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vaisdc_mj.model.design import DesignModel
from vaisdc_mj.model.errors import ConfigError, check_positive
from vaisdc_mj.sim.scenarios import Scenario

if TYPE_CHECKING:
    from vaisdc_mj.controllers.base import Controller
    from vaisdc_mj.sim.plants import MujocoPlant, PlantState

__all__ = [
    "RenderSettings",
    "VideoJob",
    "render_video",
    "Recording",
    "record",
    "render_frames",
    "write_video",
    "write_preview",
    "check_size",
    "check_writable",
    "video_job",
    "video_record",
]

_COLORS = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
]


@dataclass(frozen=True)
class RenderSettings:
    """Video settings.

    Attributes:
        width: Width of one panel (px).
        height: Height of one panel (px).
        fps: Frames per second of the video, > 0.
        camera: Camera name in the scene.
        chart_height: Height of the theta strip chart (px); 0 for none.
        duration: Seconds of the scenario to show; None: all of it.
    """

    width: int = 480
    height: int = 360
    fps: float = 30.0
    camera: str = "side"
    chart_height: int = 140
    duration: float | None = None

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 16:
                raise ConfigError(f"render {name}={v!r}; expected an integer >= 16")
        if isinstance(self.fps, bool) or not isinstance(self.fps, int | float) or not self.fps > 0:
            raise ConfigError(f"fps={self.fps!r}; expected a number > 0")
        check_positive("fps", self.fps)
        if not 1.0 <= self.fps <= 240.0:
            raise ConfigError(f"fps={self.fps!r}; expected 1 to 240 frames per second")
        if self.chart_height < 0:
            raise ConfigError(f"chart_height={self.chart_height!r}; expected >= 0")
        if self.duration is not None:
            check_positive("duration", self.duration)


@dataclass
class Recording:
    """One controller's run, with the MuJoCo state after every control step.

    Attributes:
        name: Controller name.
        t: Times of the snapshots (s).
        qpos: MuJoCo positions (n, nq).
        theta: Chord angle (n,).
        u: Input applied after each snapshot (n,).
        f: Tissue force measured at each snapshot (n,).
        theta_estimate: An estimating controller's estimate of theta at each snapshot
            (n,), drawn against the true one; None for a controller that reads the state.
    """

    name: str
    t: np.ndarray
    qpos: np.ndarray
    theta: np.ndarray
    u: np.ndarray
    f: np.ndarray
    theta_estimate: np.ndarray | None = None


def record(plant: MujocoPlant, controller: Controller, scenario: Scenario) -> Recording:
    """Run ``controller`` on the MuJoCo ``plant`` through the closed loop; keep ``qpos`` per sample.

    The run is `simulate`'s, so preview, delay, noise and the actuator's range are
    those of ``compare``; a run that ends early shows what happened until then.
    """
    from vaisdc_mj.sim.simulation import simulate

    qs: list[np.ndarray] = []
    fs: list[float] = []

    def snapshot(_k: int, state: PlantState) -> None:
        qs.append(plant.data.qpos.copy())
        fs.append(float(state.f_measured))

    tr = simulate(plant, controller, scenario, on_sample=snapshot)
    u = np.append(tr.u, tr.u[-1] if tr.u.size else 0.0)  # the last sample holds the last input
    est = None
    if getattr(controller, "estimates", None):  # (one per period; the last sample holds it)
        th = np.array(controller.estimates)[: tr.n_steps, 1]
        est = np.append(th, th[-1])
    return Recording(
        controller.name, tr.t.copy(), np.array(qs), tr.z[:, 1].copy(), u, np.array(fs), est
    )


def _font(size: int):
    from PIL import ImageFont

    try:
        from matplotlib import font_manager

        return ImageFont.truetype(font_manager.findfont("DejaVu Sans"), size)
    except Exception:  # noqa: BLE001 - fall back to Pillow's own font
        return ImageFont.load_default(size=size)


def force_arrow(scene, tip: np.ndarray, f: float, fmax: float) -> None:
    """Add an arrow for the tissue force pushing the tip towards the base (-z)."""
    import mujoco

    if scene.ngeom >= scene.maxgeom or f <= 0:
        return
    length = 0.05 + 0.12 * min(f / max(fmax, 1e-9), 1.0)
    g = scene.geoms[scene.ngeom]
    start = tip + np.array([0.0, 0.0, 0.02 + length])
    mujoco.mjv_initGeom(
        g,
        mujoco.mjtGeom.mjGEOM_ARROW,
        np.zeros(3),
        np.zeros(3),
        np.zeros(9),
        np.array([0.9, 0.1, 0.1, 1.0], dtype=np.float32),
    )
    mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_ARROW, 0.006, start, tip + np.array([0, 0, 0.02]))
    scene.ngeom += 1


def render_frames(
    model,
    recordings: Sequence[Recording],
    settings: RenderSettings,
    title: str = "",
    progress: Callable[[int, int], None] | None = None,
) -> list[np.ndarray]:
    """Compose the video frames (H, W, 3) uint8 for ``recordings`` on ``model``.

    Long: the per-frame compositing loop (panels, inset, labels, chart) keeps its renderers
    and fonts in one scope.
    """
    import mujoco
    from PIL import Image, ImageDraw

    s = settings
    check_size(model, s)
    end = min(float(r.t[-1]) for r in recordings) if s.duration is None else s.duration
    end = min(end, max(float(r.t[-1]) for r in recordings))
    # Frames at 0, 1/fps, ... below the end: a clip of `end` seconds has end * fps frames.
    n_frames = max(1, int(round(end * s.fps)))
    times = np.arange(n_frames) / s.fps
    data = mujoco.MjData(model)
    tip = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "tip")
    fmax = max(float(np.max(r.f)) for r in recordings)
    W, H, C = s.width * len(recordings), s.height, s.chart_height
    font, small = _font(max(11, s.height // 22)), _font(max(10, s.height // 28))
    th_lim = max(0.05, 1.1 * max(float(np.max(np.abs(r.theta))) for r in recordings))
    th_lim = min(th_lim, np.pi)
    frames = []
    # The elastic rung's close view of the contact, an inset at true scale (a third of a
    # panel), and the indentation in the text.
    contact_cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "contact")
    inset = None
    if contact_cam >= 0:
        inset = mujoco.Renderer(model, max(16, s.height // 3), max(16, s.width // 3))
        pad = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "tissue_geom")
        tip_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "tip_geom")
    with mujoco.Renderer(model, s.height, s.width) as renderer:
        for j, t in enumerate(times):
            canvas = Image.new("RGB", (W, H + C), (255, 255, 255))
            draw = ImageDraw.Draw(canvas)
            for i, rec in enumerate(recordings):
                k = min(int(np.searchsorted(rec.t, t + 1e-9, side="right")) - 1, len(rec.t) - 1)
                k = max(k, 0)
                data.qpos[:] = rec.qpos[k]
                mujoco.mj_kinematics(model, data)
                mujoco.mj_camlight(model, data)  # cameras follow the new pose
                renderer.update_scene(data, camera=s.camera)
                force_arrow(renderer.scene, data.xpos[tip].copy(), rec.f[k], fmax)
                canvas.paste(Image.fromarray(renderer.render()), (i * s.width, 0))
                x0 = i * s.width
                indent = None
                if inset is not None:
                    inset.update_scene(data, camera="contact")
                    iw, ih = inset.width, inset.height
                    at = (x0 + s.width - iw - 6, H - ih - 6)
                    canvas.paste(Image.fromarray(inset.render()), at)
                    draw.rectangle(
                        [at[0], at[1], at[0] + iw - 1, at[1] + ih - 1], outline=(40, 40, 40)
                    )
                    face = float(data.geom_xpos[pad, 2] - model.geom_size[pad, 2])
                    top = float(data.geom_xpos[tip_geom, 2] + model.geom_size[tip_geom, 0])
                    indent = max(0.0, top - face)
                color = _COLORS[i % len(_COLORS)]
                draw.rectangle([x0, 0, x0 + s.width - 1, H - 1], outline=color, width=2)
                draw.text(
                    (x0 + 8, 6),
                    rec.name,
                    fill=color,
                    font=font,
                    stroke_width=2,
                    stroke_fill=(255, 255, 255),
                )
                lines = [
                    f"t = {t:5.2f} s",
                    f"theta = {rec.theta[k]:+.3f} rad",
                    f"u = {rec.u[k]:+6.2f} N",
                    f"f = {rec.f[k]:5.2f} N",
                ]
                if rec.theta_estimate is not None:
                    lines.insert(2, f"estimate = {rec.theta_estimate[k]:+.3f} rad")
                if indent is not None:
                    lines.append(f"indentation = {1e3 * indent:4.1f} mm")
                for li, text in enumerate(lines):
                    pos = (x0 + 8, 8 + (li + 1) * (small.size + 4))
                    draw.text(
                        pos,
                        text,
                        fill=(15, 15, 15),
                        font=small,
                        stroke_width=2,
                        stroke_fill=(255, 255, 255),
                    )
            if C:
                _chart(draw, recordings, t, end, th_lim, (0, H, W, H + C), small, title)
            frames.append(np.asarray(canvas))
            if progress:
                progress(j + 1, n_frames)
    if inset is not None:
        inset.close()
    return frames


def check_size(model, settings: RenderSettings) -> None:
    """Raise unless the panel fits the model's offscreen buffer and the camera exists."""
    import mujoco

    vis = model.vis.global_
    s = settings
    if s.width > vis.offwidth or s.height > vis.offheight:
        raise ConfigError(
            f"panel size {s.width}x{s.height} exceeds the offscreen buffer "
            f"{vis.offwidth}x{vis.offheight} set in the scene's <visual><global>"
        )
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, s.camera) < 0:
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
        raise ConfigError(f"unknown camera {s.camera!r}; expected one of: {', '.join(names)}")


def _chart(draw, recordings, t, end, lim, box, font, title) -> None:
    x0, y0, x1, y1 = box
    pad_l, pad_r, pad_t, pad_b = 50, 10, 8, 18
    ax0, ax1, ay0, ay1 = x0 + pad_l, x1 - pad_r, y0 + pad_t, y1 - pad_b
    draw.rectangle([ax0, ay0, ax1, ay1], outline=(120, 120, 120))
    ymid = (ay0 + ay1) / 2
    draw.line([ax0, ymid, ax1, ymid], fill=(200, 200, 200))
    draw.text((x0 + 4, ay0), f"{lim:+.2f}", fill=(80, 80, 80), font=font)
    draw.text((x0 + 4, ay1 - font.size), f"{-lim:+.2f}", fill=(80, 80, 80), font=font)
    draw.text((x0 + 4, ymid - font.size / 2), "theta", fill=(80, 80, 80), font=font)
    span = max(end, 1e-9)

    def xy(tt, th):
        return ax0 + (ax1 - ax0) * tt / span, ymid - (ay1 - ay0) / 2 * np.clip(th / lim, -1, 1)

    for i, rec in enumerate(recordings):
        sel = rec.t <= t + 1e-9
        if np.count_nonzero(sel) >= 2:
            color = _COLORS[i % len(_COLORS)]
            pts = [xy(a, b) for a, b in zip(rec.t[sel], rec.theta[sel], strict=True)]
            draw.line(pts, fill=color, width=2)
            if rec.theta_estimate is not None:  # the estimate: thin, in a lighter shade
                est = [xy(a, b) for a, b in zip(rec.t[sel], rec.theta_estimate[sel], strict=True)]
                light = tuple(int(c + (255 - c) * 0.55) for c in color)
                draw.line(est, fill=light, width=1)
    cx = xy(t, 0)[0]
    draw.line([cx, ay0, cx, ay1], fill=(60, 60, 60))
    label = f"{title}   time {t:.2f} / {end:.2f} s" if title else f"time {t:.2f} / {end:.2f} s"
    draw.text((ax0, ay1 + 2), label, fill=(60, 60, 60), font=font)


def check_writable(path: Path) -> None:
    """Raise a one-line `ConfigError` unless a file can be created next to ``path``."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=parent, prefix=".probe-", delete=True):
            pass
    except OSError as e:
        raise ConfigError(f"output path {str(path)!r} is not writable: {e.strerror}") from None


def write_video(frames: Sequence[np.ndarray], path: Path, fps: float) -> Path:
    """Write ``frames`` as an H.264 mp4 at ``path`` (atomically: no partial file)."""
    import imageio_ffmpeg
    import mediapy

    path = Path(path)
    if path.suffix.lower() != ".mp4":
        raise ConfigError(f"output {str(path)!r} must end in .mp4")
    check_writable(path)
    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())
    tmp = path.with_name(f".{path.stem}.partial.mp4")
    try:
        mediapy.write_video(tmp, list(frames), fps=fps, codec="h264", crf=20)
        os.replace(tmp, path)
    except RuntimeError as e:  # ffmpeg's failure (a full disk, among others): one line
        raise OSError(
            f"ffmpeg could not write {str(path)!r}: {' '.join(str(e).split())[-200:]}"
        ) from None
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_preview(
    frames: Sequence[np.ndarray], path: Path, count: int = 4, width: int = 960
) -> Path:
    """Write a small PNG strip of ``count`` evenly spaced frames, scaled to ``width``."""
    from PIL import Image

    path = Path(path)
    check_writable(path)
    idx = np.linspace(0, len(frames) - 1, count).round().astype(int)
    strip = np.concatenate([frames[i] for i in idx], axis=0)
    img = Image.fromarray(strip)
    scale = width / img.width
    img = img.resize((width, max(1, round(img.height * scale))), Image.LANCZOS)
    tmp = path.with_name(f".{path.stem}.partial.png")
    img.save(tmp, optimize=True)
    os.replace(tmp, path)
    return path


@dataclass(frozen=True)
class VideoJob:
    """Everything one ``render`` video depends on (saved as JSON beside the mp4).

    Attributes:
        scenario: The scenario every controller runs.
        controllers: Controller names, one panel each.
        chain: The MuJoCo chain's settings (`ChainSettings`).
        settings: Video settings.
        designs: Per panel, the design model its controller is designed on (None: the
            plant's paper model); empty: the paper model for every panel.
    """

    scenario: Scenario
    controllers: tuple[str, ...]
    chain: Any
    settings: RenderSettings
    designs: tuple[DesignModel | None, ...] = ()

    def __post_init__(self) -> None:
        if self.designs and len(self.designs) != len(self.controllers):
            raise ConfigError(
                f"{len(self.designs)} design models for {len(self.controllers)} controllers"
            )

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description."""
        from vaisdc_mj.model.configtools import to_plain

        return {
            "scenario": self.scenario.to_dict(),
            "controllers": list(self.controllers),
            "chain": to_plain(self.chain),
            "settings": to_plain(self.settings),
            "design_files": [None if d is None else d.source for d in self.designs],
        }


def check_job(job: VideoJob, out: Path, preview: Path | None = None) -> tuple[Any, list[Any]]:
    """Check every input of a video (paths, panel size, camera, scenario, design models).

    Writes nothing: an output directory that does not exist yet is not created here.
    Returns the plant and the controllers' design models.
    """
    from vaisdc_mj.model.errors import check_can_create
    from vaisdc_mj.sim.plants import make_plant

    if Path(out).suffix.lower() != ".mp4":
        raise ConfigError(f"--out {str(out)!r} must end in .mp4")
    check_can_create(Path(out), "--out")
    if preview is not None:
        if Path(preview).suffix.lower() != ".png":
            raise ConfigError(f"--preview {str(preview)!r} must end in .png")
        check_can_create(Path(preview), "--preview")
    plant = make_plant("mujoco", job.chain)
    check_size(plant.model, job.settings)
    plant.check_scenario(job.scenario)
    shown, length = job.settings.duration, job.scenario.duration
    if shown is not None and shown > length:
        raise ConfigError(
            f"--duration {shown:g} s is longer than the scenario ({length:g} s); at most {length:g}"
        )
    from vaisdc_mj.controllers import make_controller

    designs = []
    for name, model in zip(
        job.controllers, job.designs or (None,) * len(job.controllers), strict=True
    ):
        if model is None:
            designs.append(plant.design_model)
        else:
            model.check_period(job.scenario.dt)
            designs.append(model)
        make_controller(name, designs[-1], job.scenario.dt)  # (a design it cannot take)
    return plant, designs


def render_video(
    job: VideoJob,
    out: Path,
    preview: Path | None = None,
    progress: Callable[[str], None] | None = None,
    frames_done: Callable[[int, int], None] | None = None,
    checked: tuple[Any, list[Any]] | None = None,
) -> tuple[Path, list[np.ndarray]]:
    """Simulate every controller of ``job`` on the MuJoCo plant and write the mp4 at ``out``.

    All inputs are checked (camera, panel size, paths, scenario) before the first run,
    by `check_job`, or already were: ``checked`` is its result for these arguments.
    ``progress`` gets messages; ``frames_done`` gets ``(frames composed, frames in
    all)`` after every frame (a progress bar; without one, every 30th frame is a message).
    """
    from vaisdc_mj.controllers import make_controller

    plant, designs = checked if checked is not None else check_job(job, out, preview)
    given = job.designs or (None,) * len(job.controllers)
    recs = []
    for name, design, own in zip(job.controllers, designs, given, strict=True):
        if progress:
            progress(f"simulating {name}")
        ctrl = make_controller(name, design, job.scenario.dt)
        if job.designs:
            ctrl.name = f"{name} ({'paper' if own is None else design.kind})"
            if getattr(ctrl, "sensors", ()):  # (an estimating controller: what it reads)
                ctrl.name = f"{ctrl.name}: {', '.join(ctrl.sensors)}"
        recs.append(record(plant, ctrl, job.scenario))
    title = f"{job.scenario.name}, N = {plant.layout.segments}, {job.chain.tissue}"
    try:

        def frame_progress(j: int, n: int) -> None:
            if frames_done:
                frames_done(j, n)
            elif progress and (j % 30 == 1 or j == n):
                progress(f"frame {j}/{n}")

        frames = render_frames(
            plant.model, recs, job.settings, title=title, progress=frame_progress
        )
    except ConfigError:
        raise
    except Exception as e:  # noqa: BLE001 - a GL failure is the user's environment: one line
        raise ConfigError(f"rendering failed: {' '.join(str(e).split())}") from None
    path = write_video(frames, Path(out), job.settings.fps)
    if preview is not None:
        write_preview(frames, Path(preview))
    return path, frames


def video_job(
    scenario: str,
    controllers: tuple[str, ...],
    chain: Any,
    settings: RenderSettings,
    *,
    seed: int | None = None,
    design: Any = None,
    out: Path,
    preview: Path | None = None,
) -> tuple[VideoJob, tuple[Any, list[Any]]]:
    """The job of one clip and its checked inputs (`check_job`), before any output."""
    from vaisdc_mj.sim.scenarios import get_scenario

    job = VideoJob(
        scenario=get_scenario(scenario, seed=seed),
        controllers=controllers,
        chain=chain,
        settings=settings,
        designs=() if design is None else (design,) * len(controllers),
    )
    return job, check_job(job, out, preview)


def video_record(frames: list[Any], settings: RenderSettings) -> dict[str, Any]:
    """The clip's frames, size and rate (the sidecar's ``video``, what `check-video` reads)."""
    h, w = frames[0].shape[:2]
    return {"frames": len(frames), "width": w, "height": h, "fps": settings.fps}
