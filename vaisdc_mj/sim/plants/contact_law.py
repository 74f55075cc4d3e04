"""The elastic tissue rung's contact laws, and MuJoCo's contact fitted to them.

A rigid sphere of radius ``R`` (the tool's tip) indenting an elastic half-space of
Young's modulus ``E`` and Poisson's ratio ``nu`` (the tissue), with ``E* = E / (1 -
nu^2)``:

* Hertz (small indentation): ``F = (4/3) E* sqrt(R) delta^1.5``, contact radius
  ``a = sqrt(R delta)``.
* Sneddon's exact solution for the sphere (I. N. Sneddon, Int. J. Eng. Sci. 3:47-57,
  1965), valid for any contact radius ``a < R``: ``delta = (a/2) ln((R+a)/(R-a))`` and
  ``F = (E*/2) [(a^2 + R^2) ln((R+a)/(R-a)) - 2 a R]``. It reduces to Hertz as ``a/R -> 0``
  and is the rung's law: Hertz overestimates it by 5% at ``a/R = 0.64`` (``delta/R``
  about 0.5), which soft tissue on an 8 mm tip reaches at 2 N.
* Mindlin's tangential stiffness of a stuck contact: ``k_t = 8 G* a`` with ``G* = G / (2 -
  nu)``, ``G = E / (2 (1 + nu))`` (rigid sphere on an elastic half-space).

MuJoCo's static contact force for penetration ``r`` with a direct ``solref = (-k', -b')``
and ``solimp = (dmin, dmax, width, mid, power)`` is ``f = k' d(r)^2 r / (dmax^2 (1 - d(r))
A)``, ``d`` the impedance sigmoid and ``A`` the contact row's ``efc_diagA`` (measured on
MuJoCo 4.1 against static penetrations; tested). `fit_contact` chooses the solimp and
``kappa = k' / (dmax^2 A)`` that follow Sneddon's law over a force range, with the
impedance small (``d <= 2.5e-3``): the contact's regularisation then far exceeds the
bodies' inverse inertia, so the contact is that nonlinear spring dynamically too, not
only at rest.

This module is arithmetic only (no MuJoCo): the generator and the tests share it.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, minimize

__all__ = [
    "ContactFit",
    "SNEDDON_MAX_RATIO",
    "effective_modulus",
    "hertz_force",
    "sneddon",
    "sneddon_radius",
    "sneddon_indentation",
    "sneddon_stiffness",
    "hertz_validity_force",
    "mindlin_stiffness",
    "impedance",
    "mujoco_static_force",
    "fit_contact",
    "spring_held_buckling",
]

#: The largest contact radius over sphere radius the rung accepts: beyond it the
#: indentation passes 1.3 R and the contact nears the sphere's equator, where a tool's
#: tip is no longer a sphere.
SNEDDON_MAX_RATIO = 0.9
#: MuJoCo's smallest impedance (``mjMINIMP``): the fitted contact's at zero penetration.
_D_MIN = 1e-4
#: The largest solimp power the fit uses (see `fit_contact`).
_MAX_POWER = 60.0


def effective_modulus(young: float, poisson: float) -> float:
    """``E* = E / (1 - nu^2)`` (Pa) of an elastic half-space against a rigid indenter."""
    return young / (1.0 - poisson**2)


def hertz_force(delta: np.ndarray | float, e_star: float, radius: float) -> np.ndarray:
    """Hertz's force (N) of a rigid sphere indenting by ``delta`` (m)."""
    d = np.clip(np.asarray(delta, dtype=float), 0.0, None)
    return 4.0 / 3.0 * e_star * math.sqrt(radius) * d**1.5


def sneddon(a: np.ndarray | float, e_star: float, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """``(delta, F)`` of Sneddon's sphere at contact radius ``a`` (m; ``0 <= a < R``)."""
    a = np.asarray(a, dtype=float)
    lg = np.log((radius + a) / (radius - a))
    delta = a / 2.0 * lg
    force = e_star / 2.0 * ((a**2 + radius**2) * lg - 2.0 * a * radius)
    return delta, force


def sneddon_radius(force: float, e_star: float, radius: float) -> float:
    """The contact radius (m) at which Sneddon's sphere carries ``force`` (N)."""
    if force <= 0:
        return 0.0
    return float(
        brentq(lambda a: float(sneddon(a, e_star, radius)[1]) - force, 0.0, radius * (1 - 1e-12))
    )


def sneddon_indentation(force: float, e_star: float, radius: float) -> float:
    """The indentation (m) at which Sneddon's sphere carries ``force`` (N)."""
    return float(sneddon(sneddon_radius(force, e_star, radius), e_star, radius)[0])


def sneddon_stiffness(force: float, e_star: float, radius: float) -> float:
    """``dF/d delta`` (N/m) of Sneddon's law at ``force``: ``2 E* a`` exactly.

    (``dF/da = 2 E* a d(delta)/da`` holds term by term; as for Hertz, the normal
    stiffness of a circular contact is ``2 E* a``.)
    """
    return 2.0 * e_star * sneddon_radius(force, e_star, radius)


def hertz_validity_force(e_star: float, radius: float, tolerance: float = 0.05) -> float:
    """The force (N) up to which Hertz is within ``tolerance`` of Sneddon's sphere."""

    def excess(a: float) -> float:
        delta, force = sneddon(a, e_star, radius)
        return float(hertz_force(delta, e_star, radius) / force) - 1.0 - tolerance

    a = brentq(excess, 1e-6 * radius, radius * (1 - 1e-9))
    return float(sneddon(a, e_star, radius)[1])


def mindlin_stiffness(young: float, poisson: float, a: float) -> float:
    """Mindlin's tangential stiffness ``8 G* a`` (N/m) of a stuck contact of radius ``a``."""
    g = young / (2.0 * (1.0 + poisson))
    return 8.0 * g / (2.0 - poisson) * a


def impedance(r: np.ndarray | float, solimp: tuple[float, ...]) -> np.ndarray:
    """MuJoCo's impedance ``d(r)`` at penetration ``r`` (m) for ``solimp`` (5 values)."""
    dmin, dmax, width, mid, power = solimp
    x = np.clip(np.asarray(r, dtype=float) / width, 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        low = x**power / mid ** (power - 1.0)
        high = 1.0 - (1.0 - x) ** power / (1.0 - mid) ** (power - 1.0)
    return dmin + (dmax - dmin) * np.where(x <= mid, low, high)


def mujoco_static_force(
    r: np.ndarray | float, kappa: float, solimp: tuple[float, ...]
) -> np.ndarray:
    """MuJoCo's static contact force (N) at penetration ``r`` (m): ``kappa d^2 r / (1 - d)``."""
    d = impedance(r, solimp)
    return kappa * d**2 * np.clip(np.asarray(r, dtype=float), 0.0, None) / (1.0 - d)


@dataclass(frozen=True)
class ContactFit:
    """MuJoCo's contact fitted to Sneddon's sphere over a force range.

    Attributes:
        solimp: The contact's ``solimp`` (dmin, dmax, width, midpoint, power).
        kappa: ``k' / (dmax^2 A)`` (N/m): the direct stiffness ``k'`` is ``kappa dmax^2 A``
            with ``A`` the compiled contact's ``efc_diagA``.
        force_range: The forces fitted (N).
        max_error: The largest relative error of the static force against Sneddon's over
            the range.
        hertz_error: The largest relative error against Hertz up to `hertz_force_limit`.
        hertz_force_limit: The force up to which Hertz is within 5% of Sneddon (N).
    """

    solimp: tuple[float, float, float, float, float]
    kappa: float
    force_range: tuple[float, float]
    max_error: float
    hertz_error: float
    hertz_force_limit: float


@functools.lru_cache(maxsize=32)
def fit_contact(e_star: float, radius: float, f_lo: float, f_hi: float) -> ContactFit:
    """Fit MuJoCo's static contact law to Sneddon's sphere over ``[f_lo, f_hi]`` N.

    The impedance rises from MuJoCo's smallest, ``1e-4``, as ``1 - (1 - r/width)^power``
    (midpoint 0.001); with ``d`` small the force is ``kappa d^2 r``, so the fit chooses
    the rise (``dmax / dmin``, width, power) that makes ``d^2 r`` follow Sneddon's shape,
    minimax in the logarithm over 120 forces spaced evenly in ``log a``, against Sneddon's
    force everywhere and Hertz's too where Hertz holds (within 5% of Sneddon), and
    ``kappa`` centres the error. Several starts of Nelder-Mead; deterministic.

    Long: the fit, its minimax objective and its stated errors share the grid and the Hertz
    range; split, they would pass the same arrays around.

    Example:
        >>> fit = fit_contact(effective_modulus(5e4, 0.45), 0.008, 0.1, 5.0)
        >>> bool(fit.max_error < 0.05 and fit.hertz_error < 0.05)
        True
    """
    a_lo, a_hi = sneddon_radius(f_lo, e_star, radius), sneddon_radius(f_hi, e_star, radius)
    delta, force = sneddon(np.geomspace(a_lo, a_hi, 120), e_star, radius)
    mid = 1e-3

    def solimp_of(z: np.ndarray) -> tuple[float, float, float, float, float]:
        rho, width = 1.0 + math.exp(z[0]), math.exp(z[1]) * delta[-1]
        # power <= _MAX_POWER: MuJoCo scales the rise below the midpoint by mid^(1 - power),
        # which overflows (NaN at the first touch) for a power much larger.
        power = 1.0 + (_MAX_POWER - 1.0) / (1.0 + math.exp(-z[2]))
        return (_D_MIN, _D_MIN * rho, width, mid, power)

    def log_error(z: np.ndarray) -> np.ndarray:
        d = impedance(delta, solimp_of(z))
        return np.log(d**2 * delta / (1.0 - d)) - np.log(force)

    # Hertz's force where it holds (within 5% of Sneddon's): the fit follows it there too.
    f_hz = hertz_validity_force(e_star, radius)
    near = force <= f_hz
    hertz_gap = np.log(hertz_force(delta[near], e_star, radius)) - np.log(force[near])

    def spread(z: np.ndarray) -> float:
        g = log_error(z)
        both = np.concatenate([g, g[near] - hertz_gap])
        return float(both.max() - both.min()) / 2.0

    best = None
    for z0 in (
        (0.0, 0.0, 1.0),
        (1.0, 0.5, 2.0),
        (0.5, 1.0, 1.0),
        (1.0, -0.3, 2.5),
        (0.1, 3.5, 4.7),
    ):
        res = minimize(
            spread,
            np.array(z0),
            method="Nelder-Mead",
            options={"xatol": 1e-8, "fatol": 1e-10, "maxiter": 4000},
        )
        if best is None or res.fun < best.fun:
            best = res
    assert best is not None
    g = log_error(best.x)
    both = np.concatenate([g, g[near] - hertz_gap])
    kappa = math.exp(-(both.max() + both.min()) / 2.0)
    solimp = solimp_of(best.x)
    rel = kappa * np.exp(g) - 1.0
    hz_r = np.linspace(0.0, sneddon_indentation(min(f_hz, f_hi), e_star, radius), 200)[1:]
    hz_r = hz_r[hertz_force(hz_r, e_star, radius) >= f_lo]
    hz = mujoco_static_force(hz_r, kappa, solimp) / hertz_force(hz_r, e_star, radius) - 1.0
    return ContactFit(
        solimp=solimp,
        kappa=kappa,
        force_range=(f_lo, f_hi),
        max_error=float(np.max(np.abs(rel))),
        hertz_error=float(np.max(np.abs(hz))) if hz.size else 0.0,
        hertz_force_limit=f_hz,
    )


def spring_held_buckling(bending_stiffness: float, length: float, k: float) -> float:
    """Buckling load (N) of a clamped column whose tip is held sideways by a spring ``k``.

    The smallest ``P`` with ``k L^3 / EI = (alpha L)^3 / (alpha L - tan(alpha L))``,
    ``alpha^2 = P / EI``: ``pi^2 EI / (4 L^2)`` (the free column) as ``k -> 0`` and the
    clamped-pinned column's ``(4.4934 / L)^2 EI`` as ``k -> infinity``.
    """
    EI, L = bending_stiffness, length
    if k <= 0:
        return math.pi**2 * EI / (4.0 * L**2)
    target = k * L**3 / EI

    def g(x: float) -> float:  # (alpha L)^3 - target (alpha L - tan alpha L), 0 at the root
        return x**3 - target * (x - math.tan(x))

    # The root lies between pi/2 (tan's pole: the free column) and 4.4934 (clamped-pinned).
    x = brentq(g, math.pi / 2 + 1e-12, 4.493409457909064, xtol=1e-14)
    return x**2 * EI / L**2
