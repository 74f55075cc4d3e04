"""The flex tissue block: its mesh, its material against E A / H, its bad settings."""

import math
from collections import Counter
from dataclasses import replace

import numpy as np
import pytest

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.plants.flex_block import block_mesh, flat_press, flex_block, hertz_delta


def _faces(T: np.ndarray) -> Counter:
    faces = Counter()
    for t in T:
        for drop in range(4):
            faces[tuple(sorted(np.delete(t, drop)))] += 1
    return faces


def test_block_mesh_is_conforming_positive_and_fills_the_box():
    b = replace(flex_block(), finest=0.004, growth=1.8)
    P, T = block_mesh(b)
    wx, wy, H = b.size
    p = P[T]
    vol = np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), p[:, 3] - p[:, 0])
    assert vol.min() > 0
    assert vol.sum() / 6 == pytest.approx(4 * wx * wy * H, rel=1e-12)
    # Conforming: an interior face belongs to two tetrahedra, a boundary face to one,
    # and every face used once lies on the box's surface.
    faces = _faces(T)
    assert set(faces.values()) == {1, 2}
    for f, n in faces.items():
        if n == 1:
            q = P[list(f)]
            on = [np.allclose(q[:, 0], s) for s in (-wx, wx)]
            on += [np.allclose(q[:, 1], s) for s in (-wy, wy)]
            on += [np.allclose(q[:, 2], s) for s in (0.0, H)]
            assert any(on), q
    # Finest at the contact point: the nodes next to the origin on the face z = 0.
    xs = np.unique(P[:, 0])
    assert xs[xs > 0].min() == pytest.approx(b.finest)


def test_flat_press_matches_ea_over_h_at_nu_zero():
    # nu = 0: uniaxial strain is uniaxial stress, so E A / H is exact for any mesh; the
    # stiff flex contact adds no compliance of its own.
    b = replace(flex_block(), finest=0.006, growth=2.0, poisson=0.0)
    p = flat_press(b, 0.5)
    assert p.settled and p.warnings == 0 and p.chatter < 0.05
    assert 1.0 / p.ratio == pytest.approx(1.0, abs=0.05)


def test_a_drifting_press_is_not_settled():
    # Too short a hold for the plate to come to rest: its mean still moves.
    b = replace(flex_block(), finest=0.006, growth=2.0, poisson=0.0)
    assert not flat_press(b, 0.5, hold=0.02).settled


def test_hertz_delta_inverts_hertz():
    b = flex_block()
    d = hertz_delta(b, 0.1)
    e_star = b.young / (1 - b.poisson**2)
    assert 4 / 3 * e_star * math.sqrt(b.tip_radius) * d**1.5 == pytest.approx(0.1, rel=1e-12)


@pytest.mark.parametrize(
    "over, word",
    [
        ({"young": 0.0}, "young"),
        ({"poisson": 0.5}, "poisson"),
        ({"poisson": -0.1}, "poisson"),
        ({"growth": 0.9}, "growth"),
        ({"finest": 0.5}, "finest"),
    ],
)
def test_bad_block_settings_are_one_line_errors(over, word):
    with pytest.raises(ConfigError, match=word) as e:
        replace(flex_block(), **over)
    assert "\n" not in str(e.value)
