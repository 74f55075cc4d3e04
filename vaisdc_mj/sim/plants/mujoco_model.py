"""Generate the soft-tool MJCF for N segments from the one-segment template.

The template (``models/soft_tool/soft_tool.xml``) and the scene (``scene.xml``)
hold the physical constants: masses in the bodies, the tool length, bending
stiffness, damping ratio and tissue compliance as ``<custom><numeric>``
values. This module replicates the template segment N times, like dm_control
cartpole's ``_make_model(n_poles)``, and derives each hinge's values:

* hinge 1 sits at the base pivot, hinge ``i >= 2`` at ``s_i = (i - 1) h`` with
  ``h = l / (N - 1/2)``; the last piece is a half piece of length ``h/2``. The
  hinge compliances ``1 / k_i`` are a quadrature of the beam's compliance exact
  for polynomials of degree 2 along the tool: ``2 N EI / l`` at the base (or
  ``base_stiffness`` when set; 0 is the paper's free deflection) and
  ``EI N (N - 1) / (l (N - 1/2))`` inner, so the small-deflection tip compliance
  to a tip force or moment is the beam's at every N; large deflections and the
  Euler load converge at second order (1.0023 and 1.0005 of Euler at N = 5, 10).
* each rigid piece carries the tool's mass in proportion to its length (the last,
  half piece half as much), so the mass is spread as the beam's; the tip sphere
  carries the tip mass and its own rotary inertia.
* damping is stiffness-proportional, ``c_i = beta k_i``, with ``beta = 2 zeta /
  omega_1`` from the first bending mode of the chain clamped at its base: the tool's first
  mode has damping ratio ``zeta`` at every N, and mode n has ``beta omega_n / 2``,
  as in a beam with Kelvin-Voigt material damping. The template integrates with
  ``implicitfast``, which takes the damping implicitly: the chain's stiff internal
  modes (light pieces between stiff hinges) are then overdamped and stable at the
  template's timestep without any armature, and every bending mode keeps the
  beam's frequency. The generator checks that every mode of the linearised chain
  is stable for the integrator and timestep it writes.
* armature ``k (armature_time)^2`` (0 in the template) is an optional cap on every
  mode at ``1 / armature_time`` rad/s, kept for tools that ask for explicit
  integrators at large steps.

Overrides (for variants and sweeps) are written back into the numerics, so the
compiled model always carries the values it was built with.
"""

from __future__ import annotations

import copy
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from vaisdc_mj.model.errors import ConfigError, check_choice, check_positive
from vaisdc_mj.model.vocabulary import (
    BASES,
    INTEGRATORS,
    MAX_SEGMENTS,
    TISSUE_ALIASES,
    TISSUE_MODES,
)
from vaisdc_mj.sim.plants import contact_law
from vaisdc_mj.sim.plants.contact_law import (
    SNEDDON_MAX_RATIO,
    ContactFit,
    effective_modulus,
    fit_contact,
)

__all__ = [
    "ChainSettings",
    "ChainModel",
    "build_model",
    "chain_record",
    "mjcf_hash",
    "standalone_mjcf",
    "model_dir",
    "TISSUE_MODES",
    "BASES",
]

_TISSUE_ALIASES = TISSUE_ALIASES
#: The elastic contact's reference damping rate (1/s): friction's rows drive the tip's
#: sliding speed to 0 at this rate, so that a tip below mu f sticks (with 0 it creeps, its
#: rows resisting only acceleration). The normal row's share of it is ``d / A`` (about
#: 1e-6 s/kg): a normal damping of 1e-3 N s/m, nothing beside the tissue's series damper.
ELASTIC_FRICTION_RATE = 250.0
#: The settings only the elastic rung reads.
#: The axial rung's contact face, half its width (m): wider than any run's base travel, so
#: that the force acts along the tool axis wherever the base goes (the paper's tissue).
#: The block rides a frictionless rail that nothing pushes sideways, so it stays put; the
#: face it shows keeps the scene's size, and this wide one, in geom group 3, is not drawn.
AXIAL_FACE_HALF_WIDTH = 1.0e4

ELASTIC_FIELDS = ("tissue_young", "tissue_poisson", "tissue_radius", "tissue_relaxation_time")
_MAX_SEGMENTS = MAX_SEGMENTS


def models_root() -> Path:
    """The folder of model folders: ``$VAISDC_MODELS``, else the installed package data.

    An installed wheel carries ``models/`` as ``vaisdc_mj/models`` (read through
    `importlib.resources`); an editable install's package data is the checkout's
    ``models/`` (setuptools maps ``vaisdc_mj.models`` to it).
    """
    root = os.environ.get("VAISDC_MODELS")
    if root:
        return Path(root)
    installed = resources.files("vaisdc_mj").joinpath("models")
    if installed.is_dir():
        return Path(str(installed))
    # An editable install: setuptools' finder maps vaisdc_mj.models to the checkout's models/.
    return Path(__file__).resolve().parents[3] / "models"


def model_dir() -> Path:
    """The soft-tool model folder (``models_root() / "soft_tool"``)."""
    return models_root() / "soft_tool"


@dataclass(frozen=True)
class ChainSettings:
    """Which chain to build; None keeps the MJCF's value.

    Attributes:
        segments: Number of hinge segments N (1 to 50).
        tissue: The tissue rung, one of ``TISSUE_MODES``: ``"axial"`` (the default: the
            block presses the tip along the axis wherever the base goes), ``"fixed"`` (the block
            stays put, the tip slides on it with friction or sticks) or ``"ideal"`` (``f``
            applied at the tip along the undeflected axis, no tissue body). ``"contact"``
            is read as ``"axial"``.
        bending_stiffness: ``EI`` (N m^2), > 0.
        base: The base hinge, one of ``BASES``: ``"clamped"`` (the default, the beam's
            root ``2 EI / h``) or ``"free"`` (stiffness 0, the paper's assumption).
        base_stiffness: A sprung base instead (N m/rad, >= 0), for studies; only with
            ``base="clamped"`` (a free base has none). None: the base's own.
        inner_stiffness_scale: Factor on every inner hinge's stiffness (for
            studies: large values make the chain behave as one rigid link).
        damping_ratio: The first-mode damping ratio of the tool clamped at its base,
            >= 0; the hinges get stiffness-proportional damping that gives it at every N
            (a free or sprung base keeps the clamped tool's damping per stiffness).
        tool_mass: Mass of the flexible part (kg), > 0.
        tissue_stiffness: Contact stiffness (N/m), > 0.
        tissue_damping: Contact damping (N s/m), >= 0.
        tissue_friction: Sliding friction coefficient, >= 0 (0: frictionless); None: the
            rung's (the MJCF's ``tissue_friction`` on ``axial``, ``fixed_friction`` on
            ``fixed``, ``elastic_friction`` on ``elastic``).
        tissue_young: The elastic rung's Young's modulus ``E`` (Pa), > 0; None: the MJCF's
            ``elastic_young``.
        tissue_poisson: The elastic rung's Poisson's ratio, in (0, 0.5); None: the MJCF's.
        tissue_radius: The radius ``R`` (m) of the tip sphere that indents the elastic rung,
            > 0; None: the tool's ``tip_geom``.
        tissue_relaxation_time: The elastic rung's relaxation time (s), >= 0 (0: no
            viscosity); None: the MJCF's ``elastic_relaxation_time``.
        timestep: Physics timestep (s); None: the MJCF's.
        integrator: MuJoCo integrator (``"RK4"``, ``"implicitfast"``, ``"implicit"``,
            ``"Euler"``); None: the MJCF's (``implicitfast``, which integrates the hinges'
            damping implicitly; see the model README for why).
        model_dir: Folder holding ``soft_tool.xml`` and ``scene.xml``; None: `model_dir()`.
        model: A user's own tool MJCF (a copy of ``soft_tool.xml`` with its values and
            geometry changed, keeping the names and numerics of the model folder's README);
            its scene is the ``scene.xml`` beside it, else the package's. None: the
            package's tool (or ``model_dir``'s).
    """

    segments: int | None = None
    tissue: str = "axial"
    base: str = "clamped"
    bending_stiffness: float | None = None
    base_stiffness: float | None = None
    inner_stiffness_scale: float = 1.0
    damping_ratio: float | None = None
    tool_mass: float | None = None
    tissue_stiffness: float | None = None
    tissue_damping: float | None = None
    tissue_friction: float | None = None
    tissue_young: float | None = None
    tissue_poisson: float | None = None
    tissue_radius: float | None = None
    tissue_relaxation_time: float | None = None
    timestep: float | None = None
    integrator: str | None = None
    model_dir: str | None = None
    model: str | None = None

    def __post_init__(self) -> None:
        """Check every field: one-line errors naming the value and what is allowed.

        Long: one check per settings field, in the order of the fields.
        """
        if self.model is not None:
            m = self.model
            if not isinstance(m, str | os.PathLike) or not str(m).strip():
                raise ConfigError(f"plant.model={m!r}; expected the path of a tool MJCF file")
            if not Path(m).is_file():
                raise ConfigError(f"plant.model={str(m)!r} is not a file; expected a tool MJCF")
            object.__setattr__(self, "model", str(m))
        n = self.segments
        if n is not None and (
            isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= _MAX_SEGMENTS
        ):
            raise ConfigError(
                f"plant.segments={n!r}; expected an integer from 1 to {_MAX_SEGMENTS}"
            )
        if isinstance(self.tissue, str) and self.tissue in _TISSUE_ALIASES:
            object.__setattr__(self, "tissue", _TISSUE_ALIASES[self.tissue])
        check_choice("plant.tissue", self.tissue, TISSUE_MODES)
        check_choice("plant.base", self.base, BASES)
        if self.base == "free" and self.base_stiffness is not None:
            raise ConfigError(
                f"plant.base_stiffness={self.base_stiffness!r} with plant.base='free'; a free "
                "base has stiffness 0 (give base_stiffness with base='clamped')"
            )
        for name, zero_ok in (
            ("bending_stiffness", False),
            ("base_stiffness", True),
            ("damping_ratio", True),
            ("tool_mass", False),
            ("tissue_stiffness", False),
            ("tissue_damping", True),
            ("tissue_friction", True),
            ("tissue_young", False),
            ("tissue_radius", False),
            ("tissue_relaxation_time", True),
            ("timestep", False),
        ):
            v = getattr(self, name)
            if v is not None:
                check_positive(f"plant.{name}", v, allow_zero=zero_ok)
        if self.tissue == "axial" and self.tissue_friction:
            # Measured: at mu = 0.01-0.3 the tip loses contact in the first period and the
            # run ends in a MuJoCo warning (the axial contact is calibrated frictionless).
            raise ConfigError(
                f"plant.tissue_friction={self.tissue_friction!r} on the axial rung, which is "
                "frictionless (a tip with friction on it loses contact at once); use "
                "tissue='fixed' for a tip held by friction"
            )
        nu = self.tissue_poisson
        if nu is not None and (
            isinstance(nu, bool) or not isinstance(nu, int | float) or not 0.0 < nu < 0.5
        ):
            raise ConfigError(f"plant.tissue_poisson={nu!r}; expected a number in (0, 0.5)")
        if self.tissue != "elastic":
            for name in ELASTIC_FIELDS:
                if getattr(self, name) is not None:
                    raise ConfigError(
                        f"plant.{name}={getattr(self, name)!r} with plant.tissue="
                        f"{self.tissue!r}; only the elastic rung (tissue='elastic') has it"
                    )
        check_positive("plant.inner_stiffness_scale", self.inner_stiffness_scale)
        if self.integrator is not None:
            check_choice("plant.integrator", self.integrator, INTEGRATORS)


@dataclass(frozen=True)
class ChainModel:
    """A compiled chain and the derived values used to build it.

    Attributes:
        model: The compiled MuJoCo model.
        segments: N.
        hinge_positions: ``s_i`` along the tool (m).
        link_lengths: Length of each rigid piece (m).
        stiffness: Hinge stiffness (N m/rad).
        damping: Hinge damping (N m s/rad).
        armature: Hinge armature (kg m^2).
        bending_frequencies: The chain's undamped bending frequencies with the base held
            (rad/s, ascending; a free base's rigid rotation left out).
        values: The constants the chain was built from (after overrides).
        scene_xml: The generated scene MJCF (for inspection).
        tool_xml: The generated tool MJCF.
    """

    model: mujoco.MjModel
    segments: int
    hinge_positions: np.ndarray
    link_lengths: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    armature: np.ndarray
    bending_frequencies: np.ndarray = field(default_factory=lambda: np.zeros(0))
    values: dict[str, float] = field(default_factory=dict)
    scene_xml: str = ""
    tool_xml: str = ""


def _parse(path: Path) -> ET.ElementTree:
    try:
        return ET.parse(path)
    except FileNotFoundError:
        raise ConfigError(f"MJCF file {str(path)!r} does not exist") from None
    except ET.ParseError as e:
        raise ConfigError(f"MJCF file {str(path)!r} is malformed: {e}") from None


def _numerics(root: ET.Element) -> dict[str, ET.Element]:
    return {el.get("name"): el for el in root.iter("numeric")}


def _num(nums: dict[str, ET.Element], name: str, where: Path) -> float:
    if name not in nums:
        raise ConfigError(f"MJCF file {str(where)!r} has no <numeric name={name!r}>")
    try:
        return float(nums[name].get("data", "").split()[0])
    except (ValueError, IndexError):
        raise ConfigError(f"MJCF file {str(where)!r}: numeric {name!r} is not a number") from None


def _find(root: ET.Element, tag: str, name: str, where: Path) -> ET.Element:
    for el in root.iter(tag):
        if el.get("name") == name:
            return el
    raise ConfigError(f"MJCF file {str(where)!r} has no <{tag} name={name!r}>")


def _curvature_gauges(
    troot: ET.Element,
    tn: dict[str, ET.Element],
    s_pos: np.ndarray,
    h: float,
    N: int,
    l: float,
    free: bool,
    where: Path,
) -> int:
    """Write the curvature stations' fixed tendons and ``tendonpos`` sensors; their count.

    Station j of k (the numeric ``curvature_stations``) is a fibre Bragg grating over the
    j-th k-th of the tool: the hinges whose element midpoints lie there (the base hinge's
    element is [0, h/2], an inner hinge's [s - h/2, s + h/2]; N = 1: the whole tool). A
    hinge angle is its element's integrated curvature, so the tendon ``sum q_i / (b - a)``
    over the gauge [a, b] reads the gauge's mean curvature (1/m). A free base's hinge is
    a pin, not bending: it is in no gauge. A station with no hinge is left out; each
    gauge's [a, b] is written as the numeric ``curvature_J_gauge``.
    """
    k_raw = _num(tn, "curvature_stations", where)
    k = int(round(k_raw))
    if k != k_raw or not 0 <= k <= 9:
        raise ConfigError(f"curvature_stations={k_raw!r} in {str(where)!r}; expected 0 to 9")
    if k == 0:  # (none: the tendons cost about 6% of an N = 10 step)
        return 0
    if N == 1:
        lo, hi = np.array([0.0]), np.array([l])
    else:
        lo = np.concatenate([[0.0], s_pos[1:] - h / 2])
        hi = np.concatenate([[h / 2], s_pos[1:] + h / 2])
    groups: dict[int, list[int]] = {}
    for i in range(N):
        if i == 0 and free:
            continue
        j = min(int(0.5 * (lo[i] + hi[i]) / (l / k)), k - 1)
        groups.setdefault(j, []).append(i)
    if not groups:
        return 0
    tendon = ET.SubElement(troot, "tendon")
    sensor = troot.find("sensor")
    if sensor is None:
        sensor = ET.SubElement(troot, "sensor")
    custom = troot.find("custom")  # (where curvature_stations was read)
    for j, members in sorted(groups.items()):
        a, b = float(lo[members[0]]), float(hi[members[-1]])
        name = f"curvature_{j + 1}"
        fixed = ET.SubElement(tendon, "fixed", name=name)
        for i in members:
            ET.SubElement(fixed, "joint", joint=f"hinge_{i + 1}", coef=_fmt(1.0 / (b - a)))
        ET.SubElement(sensor, "tendonpos", name=name, tendon=name)
        ET.SubElement(custom, "numeric", name=f"{name}_gauge", data=f"{_fmt(a)} {_fmt(b)}")
    return k


def _fmt(v: float) -> str:
    return repr(float(v))


def _attr(root: ET.Element, el: ET.Element, attr: str, where: Path) -> str:
    """``attr`` of ``el``, else from its default class (one level, as the templates use)."""
    if el.get(attr) is not None:
        return el.get(attr, "")
    cls = el.get("class")
    for d in root.iter("default"):
        if d.get("class") == cls:
            child = d.find(el.tag)
            if child is not None and child.get(attr) is not None:
                return child.get(attr, "")
    raise ConfigError(f"MJCF file {str(where)!r}: {el.tag} {el.get('name')!r} has no {attr!r}")


def _compile(sroot: ET.Element, tool_xml: str, folder: Path) -> mujoco.MjModel:
    scene_xml = ET.tostring(sroot, encoding="unicode")
    try:
        return mujoco.MjModel.from_xml_string(scene_xml, {"soft_tool.xml": tool_xml.encode()})
    except ValueError as e:
        msg = " ".join(str(e).split())
        raise ConfigError(f"MJCF in {str(folder)!r} does not compile: {msg}") from None


def _world_fixed_tissue(
    body: ET.Element, geom: ET.Element, K: float, B: float, mass: float, path: Path
) -> None:
    """The fixed rung's tissue: a block that stays where the world puts it, a body.

    No lateral track. The press drives a backing plate; the face (the contact geom and
    the touch site) rides on it through a spring-damper joint of the tissue's K and B in
    SI, and the tip-face contact itself is stiff (class ``tissue_surface``), so that its
    friction is Coulomb's: sticking with the soft impedance of the axial rung would be a
    viscous creep, not a hold (docs/physics.md).
    """
    body.remove(_find(body, "joint", "tissue_track", path))
    site = _find(body, "site", "tissue_face", path)
    body.remove(geom)
    body.remove(site)
    half_h = float(geom.get("size", "0 0 0").split()[2])
    ET.SubElement(
        body,
        "inertial",
        {"pos": f"0 0 {_fmt(half_h)}", "mass": _fmt(mass), "diaginertia": "1e-4 1e-4 1e-4"},
    )
    face = ET.SubElement(body, "body", {"name": "tissue_surface"})
    ET.SubElement(
        face,
        "joint",
        {
            "name": "tissue_spring",
            "type": "slide",
            "axis": "0 0 1",
            "stiffness": _fmt(K),
            "damping": _fmt(B),
            "limited": "false",
        },
    )
    geom.set("class", "tissue_surface")
    for attr in ("solimp", "solref"):
        geom.attrib.pop(attr, None)
    face.append(geom)
    face.append(site)


def _elastic_tissue(
    body: ET.Element,
    geom: ET.Element,
    sn: dict[str, ET.Element],
    s: ChainSettings,
    radius: float,
    values: dict[str, float],
    path: Path,
) -> ContactFit:
    """The elastic rung's tissue: a light pad anchored to the world (docs/physics.md).

    The pad slides along the tool axis on ``tissue_slide``, whose spring and damper are the
    viscosity in series (a standard linear solid: the anchor is the spring's far end, moved
    by the press actuator, which applies ``k_s s + c s'`` for an anchor advanced by ``s``),
    and sideways on ``tissue_lateral_x`` / ``_y``, springs of Mindlin's stiffness at the
    operating force. The tip-pad contact follows Sneddon's sphere through MuJoCo's own
    contact: the solimp here, the solref from the compiled contact's ``efc_diagA``
    (`_elastic_solref`). Returns the contact's fit.

    Long: the rung's settings, their checks against the law's range, the series solid,
    Mindlin's springs and the MJCF edits read each other's values; the checks must all come
    before the first edit.
    """
    young = s.tissue_young if s.tissue_young is not None else _num(sn, "elastic_young", path)
    nu = s.tissue_poisson if s.tissue_poisson is not None else _num(sn, "elastic_poisson", path)
    tau = s.tissue_relaxation_time
    if tau is None:
        tau = _num(sn, "elastic_relaxation_time", path)
    ratio = _num(sn, "elastic_relaxation_ratio", path)
    f_op = _num(sn, "elastic_operating_force", path)
    m_pad = _num(sn, "elastic_pad_mass", path)
    try:
        f_lo, f_hi = (float(v) for v in sn["elastic_force_range"].get("data", "").split())
    except (KeyError, ValueError):
        raise ConfigError(
            f"{str(path)!r} needs <numeric name='elastic_force_range' data='lo hi'>"
        ) from None
    for name, v, ok in (
        ("elastic_young", young, young > 0),
        ("elastic_poisson", nu, 0 < nu < 0.5),
        ("elastic_relaxation_time", tau, tau >= 0),
        ("elastic_relaxation_ratio", ratio, 0 < ratio < 1),
        ("elastic_pad_mass", m_pad, m_pad > 0),
        ("elastic_force_range", f_lo, 0 < f_lo < f_hi),
        ("elastic_operating_force", f_op, f_lo <= f_op <= f_hi),
    ):
        if not ok:
            raise ConfigError(f"{name}={v!r} in {str(path)!r} is out of range (docs/physics.md)")
    e_star = effective_modulus(young, nu)
    f_max = float(contact_law.sneddon(SNEDDON_MAX_RATIO * radius, e_star, radius)[1])
    if f_hi > f_max:
        raise ConfigError(
            f"plant.tissue_young={young!r} Pa with a tip of radius {radius!r} m: the contact "
            f"radius reaches {SNEDDON_MAX_RATIO} R at {f_max:.3g} N, below the elastic "
            f"rung's force range up to {f_hi:g} N; expected a stiffer tissue or a larger tip"
        )
    fit = fit_contact(e_star, radius, f_lo, f_hi)
    k_inst = contact_law.sneddon_stiffness(f_op, e_star, radius)  # the contact's at f_op
    k_s = ratio / (1.0 - ratio) * k_inst  # relaxes k_inst to ratio of itself, in series
    c = tau * (k_inst + k_s)  # the held indentation's relaxation time
    a_op = contact_law.sneddon_radius(f_op, e_star, radius)
    k_t = contact_law.mindlin_stiffness(young, nu, a_op)
    # The light pad's own lateral mode critically damped (a tissue without viscosity,
    # tau = 0, has none: its energy is conserved).
    c_t = 2.0 * math.sqrt(k_t * m_pad) if tau > 0 else 0.0

    body.remove(_find(body, "joint", "tissue_track", path))
    slide = _find(body, "joint", "tissue_slide", path)
    slide.set("stiffness", _fmt(k_s))
    slide.set("damping", _fmt(c))
    at = list(body).index(slide) + 1
    for i, (axis, name) in enumerate((("1 0 0", "x"), ("0 1 0", "y"))):
        joint = ET.Element(
            "joint",
            {
                "name": f"tissue_lateral_{name}",
                "type": "slide",
                "axis": axis,
                "stiffness": _fmt(k_t),
                "damping": _fmt(c_t),
                "limited": "false",
            },
        )
        body.insert(at + i, joint)
    geom.set("class", "tissue_elastic")
    geom.set("mass", _fmt(m_pad))
    for attr in ("solimp", "solref"):
        geom.attrib.pop(attr, None)
    geom.set("solimp", " ".join(_fmt(v) for v in fit.solimp))
    values.update(
        elastic_young=young,
        elastic_poisson=nu,
        elastic_radius=radius,
        elastic_effective_modulus=e_star,
        elastic_relaxation_time=tau,
        elastic_relaxation_ratio=ratio,
        elastic_series_stiffness=k_s,
        elastic_series_damping=c,
        elastic_lateral_stiffness=k_t,
        elastic_lateral_damping=c_t,
        elastic_contact_kappa=fit.kappa,
        elastic_fit_error=fit.max_error,
        elastic_hertz_error=fit.hertz_error,
        elastic_hertz_force_limit=fit.hertz_force_limit,
        elastic_force_max=f_hi,
        elastic_force_min=f_lo,
        elastic_sneddon_force_limit=f_max,
    )
    return fit


def _elastic_solref(
    sroot: ET.Element,
    tool_xml: str,
    folder: Path,
    fit: ContactFit,
    values: dict[str, float],
    path: Path,
) -> None:
    """Write the elastic pad's direct solref ``(-kappa dmax^2 A, -dmax b)``, A its ``efc_diagA``.

    ``A`` is read from the contact MuJoCo builds at the home pose with the tip pressed
    into the pad (the same at a bent pose, tested). ``b`` is `ELASTIC_FRICTION_RATE`, for
    friction's sake; the tissue's viscosity is the pad's series damper, since a contact's
    damping cannot follow Hertzian (Hunt-Crossley) damping.
    Also writes the numerics the layout reads: ``elastic_contact`` (kappa, then solimp)
    and ``elastic_spring`` (k_s, c).
    """
    model = _compile(sroot, tool_xml, folder)
    data = mujoco.MjData(model)
    slide = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "tissue_slide")
    data.qpos[model.jnt_qposadr[slide]] = -1e-3  # the pad's face 1 mm into the tip
    mujoco.mj_forward(model, data)
    rows = np.flatnonzero(data.efc_type == mujoco.mjtConstraint.mjCNSTR_CONTACT_ELLIPTIC)
    if not rows.size:
        rows = np.flatnonzero(data.efc_type == mujoco.mjtConstraint.mjCNSTR_CONTACT_FRICTIONLESS)
    if not rows.size:
        raise ConfigError(f"{str(path)!r}: the elastic pad makes no contact with the tip")
    A = float(data.efc_diagA[rows[0]])
    k_ref = fit.kappa * fit.solimp[1] ** 2 * A
    tissue = _find(sroot, "body", "tissue", path)
    b_ref = fit.solimp[1] * ELASTIC_FRICTION_RATE
    _find(tissue, "geom", "tissue_geom", path).set("solref", f"{_fmt(-k_ref)} {_fmt(-b_ref)}")
    custom = sroot.find("custom")
    assert custom is not None
    ET.SubElement(
        custom,
        "numeric",
        name="elastic_contact",
        data=" ".join(_fmt(v) for v in (fit.kappa, *fit.solimp)),
    )
    ET.SubElement(
        custom,
        "numeric",
        name="elastic_spring",
        data=f"{_fmt(values['elastic_series_stiffness'])} {_fmt(values['elastic_series_damping'])}",
    )
    values.update(elastic_contact_weight=A)


def _tissue_friction(sroot: ET.Element, path: Path) -> list[str]:
    """The ``friction`` triple of the scene's ``tissue`` default class."""
    for d in sroot.iter("default"):
        g = d.find("geom")
        if d.get("class") == "tissue" and g is not None and g.get("friction"):
            parts = g.get("friction", "").split()
            if len(parts) == 3:
                return parts
    raise ConfigError(f"{str(path)!r}: the 'tissue' default class needs friction=\"s t r\"")


def _tissue_impedance(root: ET.Element, where: Path) -> float:
    """The tissue class's constant impedance ``d`` (its solimp must have dmin = dmax)."""
    for el in root.iter("default"):
        if el.get("class") == "tissue":
            geom = el.find("geom")
            if geom is not None and geom.get("solimp"):
                vals = [float(v) for v in geom.get("solimp", "").split()]
                if len(vals) >= 2 and vals[0] == vals[1] and 0 < vals[0] < 1:
                    return vals[0]
                raise ConfigError(
                    f"tissue solimp in {str(where)!r} must have dmin = dmax in (0, 1) "
                    "(a constant impedance), got " + geom.get("solimp", "")
                )
    raise ConfigError(f"MJCF file {str(where)!r} has no tissue default class with a solimp")


def _option(root: ET.Element) -> ET.Element:
    """The tool file's ``<option>`` element, created if it has none."""
    opt = root.find("option")
    return ET.SubElement(root, "option") if opt is None else opt


def _base_numeric(s: ChainSettings) -> float:
    # The MJCF's base_stiffness numeric: -1 marks the clamped root (2 EI / h), 0 a free base.
    if s.base == "free":
        return 0.0
    return -1.0 if s.base_stiffness is None else float(s.base_stiffness)


def bending_frequencies(model: mujoco.MjModel, stiffness: np.ndarray) -> np.ndarray:
    """The chain's undamped bending frequencies (rad/s, ascending), the base held.

    The hinges' block of MuJoCo's mass matrix at the straight pose (armature included)
    against their diagonal stiffness; zero modes (a free base's rotation) are left out.

    Example:
        >>> chain = build_model(ChainSettings(segments=1, tissue="ideal"))
        >>> omega = bending_frequencies(chain.model, chain.stiffness)
        >>> bool(abs(omega[0] - chain.values["first_mode_frequency"]) < 1e-12)
        True
    """
    return _frequencies(_hinge_mass_factor(model, len(stiffness)), stiffness)


def _hinge_mass_factor(model: mujoco.MjModel, n: int) -> np.ndarray:
    # L^-1 of the Cholesky factor of the hinges' block of the mass matrix (straight pose).
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    dofs = [
        int(model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"hinge_{i}")])
        for i in range(1, n + 1)
    ]
    return np.linalg.inv(np.linalg.cholesky(full[np.ix_(dofs, dofs)]))


def _frequencies(m_inv_half: np.ndarray, stiffness: np.ndarray) -> np.ndarray:
    w2 = np.linalg.eigvalsh(m_inv_half @ np.diag(stiffness) @ m_inv_half.T)
    # K is diagonal: one zero mode per unsprung hinge, the lowest eigenvalues.
    return np.sqrt(np.clip(w2[int(np.sum(stiffness == 0)) :], 0.0, None))


def _step_radius(omega: float, zeta: float, dt: float, explicit: bool) -> float:
    """Spectral radius of one physics step of a mode ``omega`` with damping ratio ``zeta``."""
    if explicit:  # RK4: the degree-4 Taylor polynomial of exp(dt A)
        a = dt * np.array([[0.0, 1.0], [-(omega**2), -2.0 * zeta * omega]])
        step = np.eye(2) + a + a @ a / 2 + a @ a @ a / 6 + a @ a @ a @ a / 24
    else:  # MuJoCo's Euler and implicit(fast): semi-implicit, damping implicit
        g = 1.0 / (1.0 + 2.0 * zeta * omega * dt)
        step = np.array([[1.0 - dt**2 * omega**2 * g, dt * g], [-dt * omega**2 * g, g]])
    return float(max(abs(np.linalg.eigvals(step))))


def _stable(omega: np.ndarray, beta: float, dt: float, explicit: bool) -> bool:
    """Whether one physics step holds every mode (damping ratio ``beta w / 2``)."""
    return all(
        _step_radius(float(w), beta * float(w) / 2.0, dt, explicit) <= 1.0 + 1e-9 for w in omega
    )


def _check_stable(
    model: mujoco.MjModel, omega: np.ndarray, beta: float, zeta: float, held: float, t_arm: float
) -> None:
    """Refuse a chain whose linearised bending modes grow at its integrator and step.

    ``held`` is the clamped tool's first-mode frequency, which sets ``beta = 2 zeta /
    held``: with the damping implicit, the step map holds every mode ``w`` while
    ``w^2 (dt^2 - 2 dt beta) < 4``, whence the smallest damping ratio named.
    """
    dt = float(model.opt.timestep)
    integ = mujoco.mjtIntegrator(model.opt.integrator).name.removeprefix("mjINT_")
    explicit = model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    if _stable(omega, beta, dt, explicit):
        return
    w = next(v for v in omega[::-1] if not _stable(v[None], beta, dt, explicit))
    where = f"the chain's bending mode at {w:.4g} rad/s grows with {integ} at {dt!r} s"
    if explicit:
        lo, hi = 1e-12, dt  # the largest stable step, by bisection in log(dt)
        for _ in range(60):
            mid = math.sqrt(lo * hi)
            lo, hi = (mid, hi) if _stable(omega, beta, mid, True) else (lo, mid)
        raise ConfigError(
            f"plant.integrator={integ!r}: {where}; expected integrator 'implicitfast' "
            "(the template's, which takes the damping implicitly), a timestep below "
            f"{lo:.3g} s, or armature_time > 0 in the tool MJCF"
        )
    zeta_min = max(0.0, (dt**2 - 4.0 / float(omega[-1]) ** 2) / (2.0 * dt)) * held / 2.0
    raise ConfigError(
        f"plant.damping_ratio={zeta!r}: {where} (damping time {beta:.3g} s, under half "
        f"the timestep; armature_time {t_arm!r} s); expected damping_ratio >= "
        f"{1.001 * zeta_min:.3g}, a smaller timestep, or armature_time > 0"
    )


@dataclass
class _Sources:
    """The parsed tool and scene MJCF, their numerics, and where they came from."""

    folder: Path
    tool_path: Path
    scene_path: Path
    troot: ET.Element
    sroot: ET.Element
    tn: dict[str, ET.Element]
    sn: dict[str, ET.Element]


@dataclass
class _Chain:
    """The generated chain: its values, hinges and bodies (the chain step's output)."""

    N: int
    l: float
    EI: float
    zeta: float
    t_arm: float
    k: np.ndarray
    arm: np.ndarray
    clamped: float
    s_pos: np.ndarray
    lengths: np.ndarray
    bodies: list[ET.Element]
    tip: ET.Element
    tip_geom: ET.Element


@dataclass
class RungContext:
    """What a tissue rung's step reads and edits (`TISSUE_STEPS`).

    Attributes:
        settings: The chain's settings.
        sroot: The scene MJCF's root (edited in place).
        troot: The tool MJCF's root (edited in place: options, the tip).
        sn: The scene's numerics by name.
        scene_path: Where the scene came from (for messages).
        tool_path: Where the tool came from.
        tip: The tip body of the generated chain.
        tip_geom: The tip sphere.
        length: The tool's length ``l`` (m).
        values: The chain's derived values, which the step extends.
    """

    settings: ChainSettings
    sroot: ET.Element
    troot: ET.Element
    sn: dict[str, ET.Element]
    scene_path: Path
    tool_path: Path
    tip: ET.Element
    tip_geom: ET.Element
    length: float
    values: dict[str, float]


#: A rung's work after the first compile (a solref from the compiled contact), or None.
RungFinish = Callable[[mujoco.MjModel, str, Path], None] | None


def _sources(s: ChainSettings) -> _Sources:
    """Parse the tool and scene MJCF and write ``s``'s overrides into their numerics."""
    folder = Path(s.model_dir) if s.model_dir else model_dir()
    tool_path, scene_path = folder / "soft_tool.xml", folder / "scene.xml"
    if s.model is not None:  # a user's tool; its own scene beside it, else the package's
        tool_path = Path(s.model)
        if (tool_path.parent / "scene.xml").is_file():
            scene_path = tool_path.parent / "scene.xml"
    troot, sroot = _parse(tool_path).getroot(), _parse(scene_path).getroot()
    tn, sn = _numerics(troot), _numerics(sroot)
    over = {
        "segments": s.segments,
        "bending_stiffness": s.bending_stiffness,
        # The MJCF's -1 marks the clamped root (2 EI / h); the base field decides it.
        "base_stiffness": _base_numeric(s),
        "damping_ratio": s.damping_ratio,
        "tool_mass": s.tool_mass,
    }
    for k, v in over.items():
        if v is not None:
            _num(tn, k, tool_path)
            tn[k].set("data", _fmt(v))
    for k, v in (
        ("tissue_stiffness", s.tissue_stiffness),
        ("tissue_damping", s.tissue_damping),
        ("tissue_friction", s.tissue_friction),
    ):
        if v is not None:
            _num(sn, k, scene_path)
            sn[k].set("data", _fmt(v))
    return _Sources(folder, tool_path, scene_path, troot, sroot, tn, sn)


def _chain_step(src: _Sources, s: ChainSettings) -> _Chain:
    """The chain: N hinge segments from the template, their stiffness, armature and mass.

    Hinge compliances ``1 / k_i`` are the weights of a quadrature of the beam's
    compliance integral: ``w_1 = l / (2N)`` (base) and ``w = l (N - 1/2) / (N (N - 1))``
    (each inner hinge, at ``s_i = (i - 1) h``) integrate ``x^0, x^1, x^2`` exactly over the
    tool, so the chain's small-deflection compliance to any tip force and moment is the
    beam's at every N (a tip load's moment is linear along the tool). For N = 1 the single
    hinge is a pseudo-rigid-body model: ``k = pi^2 EI / (4 l)`` makes its buckling load
    ``k / l`` Euler's (``EI / l`` would buckle at 0.41 of it). Damping is written later,
    from the compiled chain's first mode (`_damping_step`).
    """
    tn, troot, tool_path = src.tn, src.troot, src.tool_path
    n_raw = _num(tn, "segments", tool_path)
    N = int(round(n_raw))
    if N != n_raw or not 1 <= N <= _MAX_SEGMENTS:
        raise ConfigError(f"segments={n_raw!r}; expected an integer from 1 to {_MAX_SEGMENTS}")
    l = _num(tn, "tool_length", tool_path)
    EI = _num(tn, "bending_stiffness", tool_path)
    zeta = _num(tn, "damping_ratio", tool_path)
    k_base = _num(tn, "base_stiffness", tool_path)
    tool_mass = _num(tn, "tool_mass", tool_path)
    t_arm = _num(tn, "armature_time", tool_path)
    for name, v in (("tool_length", l), ("bending_stiffness", EI), ("tool_mass", tool_mass)):
        if not v > 0:
            raise ConfigError(f"{name}={v!r} in {str(tool_path)!r}; expected > 0")
    for name, v in (("damping_ratio", zeta), ("armature_time", t_arm)):
        if not v >= 0:
            raise ConfigError(f"{name}={v!r} in {str(tool_path)!r}; expected >= 0")

    seg = _find(troot, "body", "segment_1", tool_path)
    tip = _find(seg, "body", "tip", tool_path)
    tip_geom = _find(tip, "geom", "tip_geom", tool_path)
    m_tip = float(tip_geom.get("mass", "0"))
    if not m_tip > 0:
        raise ConfigError(f"tip_geom mass in {str(tool_path)!r} must be > 0")

    h = l / (N - 0.5) if N > 1 else 2.0 * l
    s_pos = np.array([0.0] + [(i - 1) * h for i in range(2, N + 1)])
    lengths = np.diff(np.append(s_pos, l))
    w_inner = l * (N - 0.5) / (N * (N - 1)) if N > 1 else l
    k = np.full(N, EI / w_inner * s.inner_stiffness_scale)
    clamped = 2.0 * N * EI / l if N > 1 else math.pi**2 * EI / (4.0 * l)
    k[0] = clamped if k_base < 0 else k_base
    arm = k * t_arm**2
    bodies = _replicate(seg, tip, N, tool_path)
    for i, body in enumerate(bodies):
        body.set("pos", "0 0 0" if i == 0 else f"0 0 {_fmt(lengths[i - 1])}")
        joint = body.find("joint")
        geom = body.find("geom")
        if joint is None or geom is None:
            raise ConfigError(f"template segment in {str(tool_path)!r} needs a joint and a geom")
        joint.set("stiffness", _fmt(k[i]))
        joint.set("damping", "0")  # written below, from the compiled chain's first mode
        joint.set("armature", _fmt(arm[i]))
        geom.set("fromto", f"0 0 0 0 0 {_fmt(lengths[i])}")
        _piece_mass(body, geom, tool_mass * lengths[i] / l, float(lengths[i]))
    tip.set("pos", f"0 0 {_fmt(lengths[-1])}")
    bodies[-1].append(tip)
    return _Chain(N, l, EI, zeta, t_arm, k, arm, clamped, s_pos, lengths, bodies, tip, tip_geom)


def _replicate(seg: ET.Element, tip: ET.Element, N: int, where: Path) -> list[ET.Element]:
    """Replicate the template segment: segment_i nests segment_{i+1} (the tip set aside)."""
    seg.remove(tip)
    template = copy.deepcopy(seg)
    parent = seg
    bodies = [seg]
    for i in range(2, N + 1):
        child = copy.deepcopy(template)
        child.set("name", f"segment_{i}")
        for site in child.findall("site"):  # (the base-moment site belongs to segment 1)
            if site.get("name") == "base_moment_site":
                child.remove(site)
        for el in child.iter():
            name = el.get("name")
            if name in ("segment_1_geom", "hinge_1"):
                el.set(
                    "name",
                    name.replace("segment_1", f"segment_{i}").replace("hinge_1", f"hinge_{i}"),
                )
        parent.append(child)
        bodies.append(child)
        parent = child
    return bodies


def _piece_mass(body: ET.Element, geom: ET.Element, mass: float, length: float) -> None:
    # Mass by length, as the beam's (the last, half piece carries half), with a slender
    # rod's inertia: the capsule's radius is for display, and its caps' inertia would stay
    # as N grows (the Euler-Bernoulli beam has no rotary inertia).
    geom.set("mass", "0")
    for old in body.findall("inertial"):
        body.remove(old)
    inertial = ET.Element("inertial")
    i_t = mass * length**2 / 12.0
    inertial.set("pos", f"0 0 {_fmt(length / 2)}")
    inertial.set("mass", _fmt(mass))
    inertial.set("diaginertia", f"{_fmt(i_t)} {_fmt(i_t)} {_fmt(1e-3 * i_t)}")
    body.insert(0, inertial)


def _options_step(src: _Sources, s: ChainSettings) -> None:
    """The integrator and timestep asked for, written into the tool's ``<option>``."""
    if s.timestep is not None or s.integrator is not None:
        opt = _option(src.troot)
        if s.timestep is not None:
            opt.set("timestep", _fmt(s.timestep))
        if s.integrator is not None:
            opt.set("integrator", s.integrator)


def _ideal_rung(ctx: RungContext) -> RungFinish:
    """No tissue body: the force is applied at the tip (the press and touch sensor go)."""
    tissue_body = _find(ctx.sroot, "body", "tissue", ctx.scene_path)
    for parent_el in ctx.sroot.iter():
        for child in list(parent_el):
            if child is tissue_body or child.get("name") in ("tissue_press", "tissue_force"):
                parent_el.remove(child)
    return None


def _tissue_block(ctx: RungContext) -> tuple[ET.Element, ET.Element]:
    """The tissue body and its geom, checked; the tip sphere's radius where one is asked.

    The rung's own edits come next, then `_tissue_block_finish` (friction and pose).
    """
    tissue_body = _find(ctx.sroot, "body", "tissue", ctx.scene_path)
    tg = _find(tissue_body, "geom", "tissue_geom", ctx.scene_path)
    if not float(tg.get("mass", "0")) > 0:
        raise ConfigError(f"tissue_geom mass in {str(ctx.scene_path)!r} must be > 0")
    if ctx.settings.tissue_radius is not None:  # the sphere that indents the elastic rung
        ctx.tip_geom.set("size", _fmt(ctx.settings.tissue_radius))
    return tissue_body, tg


def _rung_friction(ctx: RungContext, friction_numeric: str) -> float:
    # The rung's own friction numeric, unless the settings give one (tissue_friction).
    s, sn = ctx.settings, ctx.sn
    name = friction_numeric if s.tissue_friction is None else "tissue_friction"
    return _num(sn, name, ctx.scene_path)


def _tissue_block_finish(
    ctx: RungContext, tissue_body: ET.Element, tg: ET.Element, mu: float
) -> None:
    """Contact dimension and friction from ``mu``; the block's face on the straight tip."""
    tg.set("condim", "1" if mu == 0 else "3")
    # Sliding friction from the numeric; torsional and rolling from the tissue class.
    tg.set("friction", " ".join([_fmt(mu), *_tissue_friction(ctx.sroot, ctx.scene_path)[1:]]))
    r_tip = float(_attr(ctx.troot, ctx.tip_geom, "size", ctx.tool_path).split()[0])
    tissue_body.set("pos", f"0 0 {_fmt(ctx.length + r_tip)}")
    K = _num(ctx.sn, "tissue_stiffness", ctx.scene_path)
    B = _num(ctx.sn, "tissue_damping", ctx.scene_path)
    ctx.values.update(tissue_stiffness=K, tissue_damping=B, tissue_friction=mu)


def _wide_face(body: ET.Element, geom: ET.Element, path: Path) -> None:
    """The axial block's face as wide as `AXIAL_FACE_HALF_WIDTH`; the drawn block as it was.

    The contact geom (and the touch site) widen and leave the drawn groups; a copy of
    the scene's geom, colliding with nothing, carries the block's look and mass.
    """
    shown = copy.deepcopy(geom)
    shown.set("name", "tissue_block")
    shown.set("contype", "0")
    shown.set("conaffinity", "0")
    body.insert(list(body).index(geom) + 1, shown)
    size = geom.get("size", "0 0 0").split()
    geom.set("size", " ".join([_fmt(AXIAL_FACE_HALF_WIDTH), *size[1:]]))
    geom.set("mass", "0")
    geom.set("group", "3")
    site = _find(body, "site", "tissue_face", path)
    pad = float(site.get("size", "0").split()[0]) - float(size[0])  # the site's margin
    site.set("size", " ".join([_fmt(AXIAL_FACE_HALF_WIDTH + pad), *site.get("size").split()[1:]]))


def _axial_rung(ctx: RungContext) -> RungFinish:
    """The paper's block: a face along the axis wherever the base goes; its contact's K, B."""
    K = _num(ctx.sn, "tissue_stiffness", ctx.scene_path)
    B = _num(ctx.sn, "tissue_damping", ctx.scene_path)
    mu = _rung_friction(ctx, "tissue_friction")
    tissue_body, tg = _tissue_block(ctx)
    _wide_face(tissue_body, tg, ctx.scene_path)
    d_imp = _tissue_impedance(ctx.sroot, ctx.scene_path)
    _tissue_block_finish(ctx, tissue_body, tg, mu)
    values = ctx.values

    def finish(model: mujoco.MjModel, tool_xml: str, folder: Path) -> None:
        # MuJoCo's negative solref (-k', -b') sets the reference acceleration
        # -b'/d v - k'/d r (at a constant impedance d), acting through the regularisation
        # R = (1 - d) / d * A, with A the sum of the two bodies' invweight0 (the diagonal
        # approximation of the contact's inverse inertia): the force is (k' r + b' v) /
        # ((1 - d) A). So k' = K (1 - d) A and b' = B (1 - d) A give the stated K and B in
        # SI; with d small, R far exceeds the true inverse inertia and the contact is that
        # spring-damper dynamically too (the model README derives it).
        B_ = mujoco.mjtObj.mjOBJ_BODY
        A = float(model.body_invweight0[mujoco.mj_name2id(model, B_, "tip"), 0]) + float(
            model.body_invweight0[mujoco.mj_name2id(model, B_, "tissue"), 0]
        )
        k_ref, b_ref = K * (1.0 - d_imp) * A, B * (1.0 - d_imp) * A
        tg.set("solref", f"{_fmt(-k_ref)} {_fmt(-b_ref)}")
        m_t = float(model.body_mass[mujoco.mj_name2id(model, B_, "tissue")])
        values.update(
            tissue_mode_frequency=math.sqrt(K / m_t),
            tissue_mode_damping_ratio=B / (2.0 * math.sqrt(K * m_t)),
        )

    return finish


def _fixed_rung(ctx: RungContext) -> RungFinish:
    """The world-fixed block: a stiff face on a spring joint; Coulomb friction holds the tip."""
    K = _num(ctx.sn, "tissue_stiffness", ctx.scene_path)
    B = _num(ctx.sn, "tissue_damping", ctx.scene_path)
    mu = _rung_friction(ctx, "fixed_friction")
    tissue_body, tg = _tissue_block(ctx)
    _tissue_impedance(ctx.sroot, ctx.scene_path)  # (checked as on every block rung)
    _world_fixed_tissue(tissue_body, tg, K, B, float(tg.get("mass", "0")), ctx.scene_path)
    # Coulomb's friction: an elliptic cone, the frictional impedance above the normal.
    opt = _option(ctx.troot)
    opt.set("cone", "elliptic")
    opt.set("impratio", _fmt(_num(ctx.sn, "fixed_impratio", ctx.scene_path)))
    _tissue_block_finish(ctx, tissue_body, tg, mu)
    return None


def _elastic_rung(ctx: RungContext) -> RungFinish:
    """The anchored, displacement-driven tissue the tip indents (`_elastic_tissue`).

    The press actuator is the anchor's spring and damper, ``k_s s + c s'``: a force step
    of the scenario is an anchor step over one physics step, whose damper force reaches
    thousands of newtons (runout: -3.9 to 4.9 kN), so it has no range to clip it (the
    forces the rung accepts are its law's, `ChainLayout.force_range`).
    """
    mu = _rung_friction(ctx, "elastic_friction")
    tissue_body, tg = _tissue_block(ctx)
    _tissue_impedance(ctx.sroot, ctx.scene_path)
    r_sphere = float(_attr(ctx.troot, ctx.tip_geom, "size", ctx.tool_path).split()[0])
    fit = _elastic_tissue(
        tissue_body, tg, ctx.sn, ctx.settings, r_sphere, ctx.values, ctx.scene_path
    )
    # A close view of the contact for the video's inset: it follows the tip (its axes the
    # world's), 15 cm in front, about 4 cm across, so the indentation shows at true scale.
    ET.SubElement(
        ctx.tip,
        "camera",
        {
            "name": "contact",
            "mode": "track",
            "pos": f"0 -0.15 {_fmt(r_sphere)}",
            "xyaxes": "1 0 0 0 0 1",
            "fovy": "15",
        },
    )
    opt = _option(ctx.troot)
    opt.set("cone", "elliptic")
    opt.set("impratio", _fmt(_num(ctx.sn, "elastic_impratio", ctx.scene_path)))
    press = _find(ctx.sroot, "motor", "tissue_press", ctx.scene_path)
    press.attrib.pop("ctrlrange", None)
    press.set("ctrllimited", "false")
    _tissue_block_finish(ctx, tissue_body, tg, mu)
    sroot, values, path = ctx.sroot, ctx.values, ctx.scene_path

    def finish(model: mujoco.MjModel, tool_xml: str, folder: Path) -> None:
        _elastic_solref(sroot, tool_xml, folder, fit, values, path)

    return finish


#: The tissue rungs' build steps, by `ChainSettings.tissue` (`TISSUE_MODES`, tested equal):
#: each edits the scene and may return what it must do after the first compile.
TISSUE_STEPS: dict[str, Callable[[RungContext], RungFinish]] = {
    "axial": _axial_rung,
    "fixed": _fixed_rung,
    "elastic": _elastic_rung,
    "ideal": _ideal_rung,
}
#: The tissue's joints per rung, for the home keyframe: none (ideal); track or spring, and
#: slide (axial, fixed); slide and the pad's two lateral springs (elastic).
_TISSUE_JOINTS = {"ideal": 0, "axial": 2, "fixed": 2, "elastic": 3}


def _keyframe_step(src: _Sources, nq: int) -> None:
    """The home keyframe: straight tool at the origin, the tissue face on the tip."""
    for key in src.sroot.iter("key"):
        if key.get("name") == "home":
            key.set("qpos", " ".join(["0"] * nq))


def _damping_step(model: mujoco.MjModel, ch: _Chain, values: dict[str, float]) -> tuple:
    """Hinge damping ``c_i = beta k_i`` from the first compile's mass matrix.

    ``zeta`` at the first mode of the tool clamped at its base: a material's damping, not
    the support's, so a free or sprung base keeps the clamped tool's beta (a free pin's
    zero mode has no ratio). Returns ``(omega, held, beta, damping)``.
    """
    m_inv_half = _hinge_mass_factor(model, ch.N)  # (one mass matrix for both spectra)
    omega = _frequencies(m_inv_half, ch.k)
    held = _frequencies(m_inv_half, np.concatenate([[ch.clamped], ch.k[1:]]))
    beta = 2.0 * ch.zeta / held[0]
    damp = beta * ch.k
    for body, c in zip(ch.bodies, damp, strict=True):
        body.find("joint").set("damping", _fmt(c))  # type: ignore[union-attr]
    values.update(
        damping_time=beta,
        first_mode_frequency=float(omega[0]) if omega.size else 0.0,
        clamped_first_mode_frequency=float(held[0]),
    )
    return omega, held, beta, damp


def build_model(settings: ChainSettings | None = None) -> ChainModel:
    """Generate and compile the scene for ``settings`` (see the module docstring).

    The steps, in order: the sources and their overrides (`_sources`), the chain
    (`_chain_step`), options, the curvature sensors (`_curvature_gauges`), the tissue rung
    (`TISSUE_STEPS`), the keyframe, a first compile for the damping (`_damping_step`) and
    the rung's solref, and the final compile with its stability check.

    Long: the orchestration of the named steps and the ChainModel it returns.
    """
    s = settings or ChainSettings()
    src = _sources(s)
    ch = _chain_step(src, s)
    _options_step(src, s)
    h = ch.l / (ch.N - 0.5) if ch.N > 1 else 2.0 * ch.l
    free = float(ch.k[0]) == 0.0
    stations = _curvature_gauges(src.troot, src.tn, ch.s_pos, h, ch.N, ch.l, free, src.tool_path)
    values = {
        "curvature_stations": float(stations),
        "segments": float(ch.N),
        "tool_length": ch.l,
        "bending_stiffness": ch.EI,
        "damping_ratio": ch.zeta,
        "base_stiffness": float(ch.k[0]),
        "inner_stiffness_scale": s.inner_stiffness_scale,
        "tool_mass": _num(src.tn, "tool_mass", src.tool_path),
        "armature_time": ch.t_arm,
        "euler_load": math.pi**2 * ch.EI / (4 * ch.l**2),
    }
    ctx = RungContext(
        settings=s,
        sroot=src.sroot,
        troot=src.troot,
        sn=src.sn,
        scene_path=src.scene_path,
        tool_path=src.tool_path,
        tip=ch.tip,
        tip_geom=ch.tip_geom,
        length=ch.l,
        values=values,
    )
    finish = TISSUE_STEPS[s.tissue](ctx)
    _keyframe_step(src, 1 + ch.N + _TISSUE_JOINTS[s.tissue])
    tool_xml = ET.tostring(src.troot, encoding="unicode")
    model = _compile(src.sroot, tool_xml, src.folder)
    omega, held, beta, damp = _damping_step(model, ch, values)
    tool_xml = ET.tostring(src.troot, encoding="unicode")
    if finish is not None:
        finish(model, tool_xml, src.folder)
    model = _compile(src.sroot, tool_xml, src.folder)
    _check_stable(model, omega, beta, ch.zeta, float(held[0]), ch.t_arm)
    return ChainModel(
        model=model,
        segments=ch.N,
        hinge_positions=ch.s_pos,
        link_lengths=ch.lengths,
        stiffness=ch.k,
        damping=damp,
        armature=ch.arm,
        bending_frequencies=omega,
        values=values,
        scene_xml=ET.tostring(src.sroot, encoding="unicode"),
        tool_xml=tool_xml,
    )


def standalone_mjcf(chain: ChainModel) -> str:
    """The compiled scene as one MJCF file, loadable by plain ``mujoco.MjModel``.

    The scene's ``<include file="soft_tool.xml"/>`` is replaced by the generated tool's
    elements (MuJoCo's own include rule), so every value keeps the generator's full
    precision (MjSpec's ``to_xml`` rounds to six digits).

    Example:
        >>> chain = build_model(ChainSettings(segments=2, tissue="elastic"))
        >>> m = mujoco.MjModel.from_xml_string(standalone_mjcf(chain))
        >>> bool((m.geom_solref == chain.model.geom_solref).all())
        True
    """
    scene = ET.fromstring(chain.scene_xml)
    tool = ET.fromstring(chain.tool_xml)
    for i, el in enumerate(list(scene)):
        if el.tag == "include" and el.get("file") == "soft_tool.xml":
            scene.remove(el)
            for j, child in enumerate(list(tool)):
                scene.insert(i + j, child)
            break
    else:
        raise ConfigError("the generated scene does not include soft_tool.xml")
    ET.indent(scene)
    head = "<!-- Generated by vaisdc-mj export-model: the compiled soft-tool scene. -->\n"
    return head + ET.tostring(scene, encoding="unicode") + "\n"


def mjcf_hash(chain: ChainModel) -> str:
    """SHA-256 of the generated scene and tool MJCF (the text MuJoCo compiled)."""
    import hashlib

    h = hashlib.sha256(chain.scene_xml.encode())
    h.update(b"\0" + chain.tool_xml.encode())
    return h.hexdigest()


def chain_record(settings: ChainSettings) -> dict[str, Any]:
    """The chain ``settings`` compile to: its MJCF hash and physical values (provenance).

    Example:
        >>> a, b = chain_record(ChainSettings()), chain_record(ChainSettings(tool_mass=0.02))
        >>> a["mjcf_sha256"] != b["mjcf_sha256"], b["values"]["tool_mass"]
        (True, 0.02)
    """
    chain = build_model(settings)
    return {"mjcf_sha256": mjcf_hash(chain), "values": chain.values, "model": settings.model}


def describe_chain(chain: ChainModel) -> dict[str, Any]:
    """JSON-ready description of the derived chain values."""
    return {
        "segments": chain.segments,
        # What was compiled, whatever file it came from: two tools, two hashes.
        "mjcf_sha256": mjcf_hash(chain),
        "values": chain.values,
        "hinge_positions": chain.hinge_positions.tolist(),
        "stiffness": chain.stiffness.tolist(),
        "damping": chain.damping.tolist(),
        "armature": chain.armature.tolist(),
        "bending_frequencies": chain.bending_frequencies[:3].tolist(),
        "timestep": float(chain.model.opt.timestep),
    }
