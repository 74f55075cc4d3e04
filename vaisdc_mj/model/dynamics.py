"""Nonlinear dynamics and linearisation of the paper's bending model.

State ``z = [x, theta, xdot, thetadot]``, input ``F`` (actuating force on the
base, N), disturbance ``f`` (tissue force on the tip along the undeflected
tool axis towards the base, N). Derived from the paper's Lagrangian (eq. 4)
through eq. 5; see ``docs/physics.md``.

Where the printed paper differs:

* eq. 9 writes ``(M + m) g sin(th) cos(th)`` in the ``thdd`` numerator; the
  correct term is ``(M + m) (f / m) sin(th)`` (no ``cos``), and ``m g`` is the
  tissue force ``f`` throughout.
* eq. 13 prints ``+m g / M`` and ``+1 / (M l)``; for the model of eq. 6-7 the
  correct entries are ``-f / M`` (xdd per theta) and ``-1 / (M l)`` (thdd per F).
"""

from __future__ import annotations

import math

import numpy as np

from vaisdc_mj.model.params import ModelParams

__all__ = [
    "accelerations",
    "rhs",
    "energy",
    "linearize",
    "input_matrix",
    "tip_position",
]


def accelerations(
    params: ModelParams, theta: float, thetadot: float, F: float, f: float
) -> tuple[float, float]:
    """Return ``(xdd, thdd)`` of the nonlinear model (the corrected paper eq. 9).

    ``D = M + m sin^2``;
    ``xdd = (F + m l thd^2 sin - f sin cos) / D``;
    ``thdd = ((M + m)(f / m) sin - F cos - m l thd^2 sin cos) / (l D)``.
    """
    M, m, l = params.M, params.m, params.l
    s = math.sin(theta)
    c = math.cos(theta)
    d = M + m * s * s
    w2 = m * l * thetadot * thetadot * s
    xdd = (F + w2 - f * s * c) / d
    thdd = ((M + m) * (f / m) * s - F * c - w2 * c) / (l * d)
    return xdd, thdd


def rhs(params: ModelParams, z: np.ndarray, F: float, f: float) -> np.ndarray:
    """Return ``dz/dt`` for state ``z`` under input ``F`` and tissue force ``f``."""
    xdd, thdd = accelerations(params, float(z[1]), float(z[3]), F, f)
    return np.array([z[2], z[3], xdd, thdd])


def energy(params: ModelParams, z: np.ndarray, f: float) -> float:
    """Return the Lagrangian energy ``T + V`` (paper eq. 2 and 3) at state ``z``.

    Conserved when ``F = 0`` and ``f`` is constant.
    """
    M, m, l = params.M, params.m, params.l
    _, th, xd, thd = (float(v) for v in z)
    kinetic = 0.5 * (M + m) * xd**2 + m * l * xd * thd * math.cos(th) + 0.5 * m * l**2 * thd**2
    return kinetic + f * l * math.cos(th)


def linearize(params: ModelParams, f: float) -> np.ndarray:
    """Return the continuous-time ``A(f)`` at ``theta = thetadot = 0`` (corrected eq. 13).

    ``A(f)`` is affine in ``f``: ``A(f) = A0 + f A1``.
    """
    A = np.zeros((4, 4))
    A[0, 2] = 1.0
    A[1, 3] = 1.0
    A[2, 1] = -f / params.M
    A[3, 1] = f * params.theta_gain
    return A


def input_matrix(params: ModelParams) -> np.ndarray:
    """Return the constant input vector ``B = [0, 0, 1/M, -1/(M l)]`` as a (4, 1) array."""
    return np.array([[0.0], [0.0], [1.0 / params.M], [-params.input_gain]])


def tip_position(params: ModelParams, z: np.ndarray) -> np.ndarray:
    """Return the tip position ``(x + l sin th, l cos th)`` for states ``z`` of shape (..., 4)."""
    z = np.asarray(z)
    return np.stack([z[..., 0] + params.l * np.sin(z[..., 1]), params.l * np.cos(z[..., 1])], -1)
