"""The video check, called directly on clips written here: frames, size, rate, motion."""

import numpy as np
import pytest

from vaisdc_mj.media.render import write_video
from vaisdc_mj.media.videocheck import check_video, read_frames
from vaisdc_mj.model.errors import ConfigError


def _clip(path, n=12, moving=True, size=(32, 48)):
    h, w = size
    frames = []
    for k in range(n):
        f = np.zeros((h, w, 3), dtype=np.uint8)
        if moving:
            f[:, (4 * k) % w : (4 * k) % w + 4] = 255  # a bar that moves each frame
        frames.append(f)
    return write_video(frames, path, fps=12.0)


def test_a_clip_reads_back_and_passes_with_its_own_numbers(tmp_path):
    path = _clip(tmp_path / "ok.mp4")
    frames, meta = read_frames(path)
    assert len(frames) == 12 and frames[0].shape == (32, 48, 3)
    assert tuple(meta["size"]) == (48, 32)
    assert check_video(path, frames=12, width=48, height=32, fps=12.0).startswith("ok:")


def test_a_clip_that_is_not_what_was_asked_is_named_with_every_problem(tmp_path):
    path = _clip(tmp_path / "ok.mp4")
    with pytest.raises(ConfigError) as e:
        check_video(path, frames=10, width=64, height=32, fps=24.0)
    msg = str(e.value)
    assert "12 frames, expected 10" in msg and "size 48x32, expected 64x32" in msg
    assert "fps, expected 24.0" in msg and "\n" not in msg
    still = _clip(tmp_path / "still.mp4", moving=False)
    with pytest.raises(ConfigError, match="frames are constant"):
        check_video(still, frames=12, width=48, height=32, fps=12.0)


def test_a_file_that_is_no_video_is_one_line(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        read_frames(tmp_path / "none.mp4")
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"not a video at all")
    with pytest.raises(ConfigError, match="is not a readable video") as e:
        read_frames(junk)
    assert "\n" not in str(e.value)
