"""Checking a written video: frame count, duration, resolution, and that it moves.

Frames are read back with imageio-ffmpeg (mediapy's reader passes ``-vsync``,
which the bundled ffmpeg no longer accepts).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vaisdc_mj.model.errors import ConfigError

__all__ = ["read_frames", "check_video"]


def read_frames(path: Path) -> tuple[list[np.ndarray], dict]:
    """All frames of ``path`` as (H, W, 3) uint8 arrays, and the stream's metadata."""
    import imageio_ffmpeg

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"video {str(path)!r} does not exist")
    gen = imageio_ffmpeg.read_frames(str(path))
    try:
        meta = next(gen)
        w, h = meta["size"]
        frames = [np.frombuffer(buf, dtype=np.uint8).reshape(h, w, 3) for buf in gen]
    except (OSError, RuntimeError, StopIteration, KeyError, ValueError) as e:
        # ffmpeg's own report is many lines; the first says what is wrong.
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ConfigError(f"{str(path)!r} is not a readable video: {first}") from None
    finally:
        gen.close()
    return frames, meta


def check_video(path: Path, *, frames: int, width: int, height: int, fps: float) -> str:
    """Raise `ConfigError` unless ``path`` has the given frames, size and rate and moves."""
    got, meta = read_frames(path)
    w, h = meta["size"]
    problems = []
    if len(got) != frames:
        problems.append(f"{len(got)} frames, expected {frames}")
    if (w, h) != (width, height):
        problems.append(f"size {w}x{h}, expected {width}x{height}")
    if abs(float(meta["fps"]) - fps) > 1e-3 * fps:
        problems.append(f"{meta['fps']} fps, expected {fps}")
    duration = len(got) / float(meta["fps"]) if meta["fps"] else 0.0
    if abs(duration - frames / fps) > 1.0 / fps:
        problems.append(f"duration {duration:.3f} s, expected {frames / fps:.3f} s")
    if got:
        diffs = [
            float(np.mean(np.abs(a.astype(np.int16) - b)))
            for a, b in zip(got[:-1], got[1:], strict=True)
        ]
        if not diffs or max(diffs) == 0.0:
            problems.append("frames are constant")
    if problems:
        raise ConfigError(f"video {str(path)!r}: " + "; ".join(problems))
    return f"ok: {path} has {len(got)} frames, {w}x{h}, {meta['fps']} fps, {duration:.2f} s"
