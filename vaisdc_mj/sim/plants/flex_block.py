"""A deformable tissue block as a MuJoCo ``flexcomp``, and the probes that judge it.

Not a rung of the plant yet (docs/physics.md, "A deformable rung: what MuJoCo's flex
gives"): these are the pieces `vaisdc-mj bench flex` measures before one is built.

- `block_mesh`: a tetrahedral mesh of a box, graded so that it is finest where the
  tool's tip touches (the middle of the face ``z = 0``), each hexahedron of a tensor grid
  split into six tetrahedra along its main diagonal (Freudenthal: conforming).
- `indentation`: the tool's tip sphere (radius from ``soft_tool.xml``) pressed with
  force ``F`` into the block held on its far side, against Hertz,
  ``F = (4/3) E / (1 - nu^2) sqrt(R) delta^(3/2)``.
- `flat_press`: a frictionless rigid plate pressing the whole face, against ``E A / H``
  (exact for ``nu = 0``, where the block is in uniaxial strain and stress at once).

The material and block constants are the scene's numerics (``flex_*`` in ``scene.xml``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import mujoco
import numpy as np

from vaisdc_mj.model.errors import ConfigError, check_positive

__all__ = ["FlexBlock", "block_mesh", "flex_block", "indentation", "flat_press", "hertz_delta"]


@dataclass(frozen=True)
class FlexBlock:
    """A flex tissue block and its material.

    Attributes:
        young: Young's modulus E (Pa), > 0.
        poisson: Poisson's ratio nu, in [0, 0.5).
        density: Mass density (kg/m^3), > 0.
        size: Half-widths along x and y and the thickness H (m).
        finest: Edge length at the contact point (m), > 0.
        growth: Ratio of neighbouring edge lengths away from it, >= 1.
        tip_radius: Radius R of the indenting sphere (m).
        contact_solref: The flex contact's solref (MuJoCo's; negative: stiffness, damping).
    """

    young: float
    poisson: float
    density: float
    size: tuple[float, float, float]
    finest: float
    growth: float
    tip_radius: float
    contact_solref: tuple[float, float] = (-1e6, -300.0)

    def __post_init__(self) -> None:
        check_positive("flex.young", self.young)
        if not 0.0 <= self.poisson < 0.5:
            raise ConfigError(f"flex.poisson={self.poisson!r}; expected 0 <= nu < 0.5")
        check_positive("flex.density", self.density)
        check_positive("flex.finest", self.finest)
        if not self.growth >= 1.0:
            raise ConfigError(f"flex.growth={self.growth!r}; expected >= 1")
        for v in self.size:
            check_positive("flex.size", v)
        if self.finest > min(self.size):
            raise ConfigError(f"flex.finest={self.finest!r} exceeds the block's size {self.size}")


def flex_block(model_dir: Path | None = None, **over: float) -> FlexBlock:
    """The scene's flex block (its ``flex_*`` numerics), with overrides.

    Read from the compiled soft-tool model (the tip sphere's radius too), as every
    other constant is.
    """
    from vaisdc_mj.sim.plants.mujoco_model import ChainSettings, build_model

    dirname = None if model_dir is None else str(model_dir)
    m = build_model(ChainSettings(segments=1, tissue="ideal", model_dir=dirname)).model

    def num(name: str, k: int = 1) -> list[float]:
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, name)
        if i < 0 or m.numeric_size[i] < k:
            raise ConfigError(f"the soft-tool scene lacks the numeric {name!r} ({k} values)")
        a = m.numeric_adr[i]
        return [float(v) for v in m.numeric_data[a : a + k]]

    tip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "tip_geom")
    block = FlexBlock(
        young=num("flex_young")[0],
        poisson=num("flex_poisson")[0],
        density=num("flex_density")[0],
        size=tuple(num("flex_size", 3)),  # type: ignore[arg-type]
        finest=num("flex_finest")[0],
        growth=num("flex_growth")[0],
        tip_radius=float(m.geom_size[tip, 0]),
    )
    return replace(block, **over) if over else block


def _axis(half: float, finest: float, growth: float, symmetric: bool) -> np.ndarray:
    # 0, finest, finest (1 + g), ... up to `half`; a last piece shorter than half the
    # one before is merged into it (no sliver elements).
    xs, step = [0.0], finest
    while xs[-1] + step < half:
        xs.append(xs[-1] + step)
        step *= growth
    if len(xs) > 1 and half - xs[-1] < 0.5 * (xs[-1] - xs[-2]):
        xs[-1] = half
    else:
        xs.append(half)
    a = np.array(xs)
    return np.concatenate([-a[:0:-1], a]) if symmetric else a


def block_mesh(block: FlexBlock) -> tuple[np.ndarray, np.ndarray]:
    """``(points (n, 3), tetrahedra (k, 4))`` of the block ``|x| <= wx, |y| <= wy, 0 <= z <= H``.

    Every tetrahedron is positively oriented; the split is conforming (each interior
    face is shared by exactly two tetrahedra).
    """
    wx, wy, H = block.size
    x = _axis(wx, block.finest, block.growth, True)
    y = _axis(wy, block.finest, block.growth, True)
    z = _axis(H, block.finest, block.growth, False)
    nx, ny, nz = len(x), len(y), len(z)
    X, Y, Z = np.meshgrid(x, y, z, indexing="ij")
    pts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    i, j, k = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), np.arange(nz - 1), indexing="ij")
    base = ((i * ny + j) * nz + k).ravel()
    # Corner c = 4a + 2b + c' of a cell, offset from its first vertex.
    off = np.array([(a * ny + b) * nz + c for a in (0, 1) for b in (0, 1) for c in (0, 1)])
    tets = []
    for p in ((4, 2, 1), (4, 1, 2), (2, 4, 1), (2, 1, 4), (1, 4, 2), (1, 2, 4)):
        # The six monotone paths from corner 0 to corner 7.
        c1, c2 = p[0], p[0] | p[1]
        tets.append(np.stack([base + off[0], base + off[c1], base + off[c2], base + off[7]], 1))
    T = np.concatenate(tets)
    P = pts[T]
    vol = np.einsum("ij,ij->i", np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), P[:, 3] - P[:, 0])
    flip = vol < 0
    T[flip, 1], T[flip, 2] = T[flip, 2].copy(), T[flip, 1].copy()
    return pts, T


def hertz_delta(block: FlexBlock, force: float) -> float:
    """Hertz's indentation (m) of a half-space by a rigid sphere at ``force`` (N)."""
    e_star = block.young / (1.0 - block.poisson**2)
    return (3.0 * force / (4.0 * e_star * math.sqrt(block.tip_radius))) ** (2.0 / 3.0)


def _model(
    block: FlexBlock, indenter: str, timestep: float, integrator: str = "discrete"
) -> mujoco.MjModel:
    pts, tets = block_mesh(block)
    wx, wy, H = block.size
    far = np.flatnonzero(np.isclose(pts[:, 2], H))
    k, b = block.contact_solref
    xml = f"""<mujoco>
  <option timestep="{timestep!r}" integrator="{integrator}" solver="CG" gravity="0 0 0"/>
  <worldbody>
    <body name="indenter" pos="0 0 0">
      <joint name="press" type="slide" axis="0 0 1" damping="5"/>
      {indenter}
    </body>
    <flexcomp name="block" type="direct" dim="3" radius="1e-5"
        mass="{block.density * 4 * wx * wy * H!r}"
        point="{" ".join(f"{v:.9g}" for v in pts.ravel())}"
        element="{" ".join(str(v) for v in tets.ravel())}">
      <elasticity young="{block.young!r}" poisson="{block.poisson!r}" damping="0.001"/>
      <contact condim="1" solref="{k!r} {b!r}" selfcollide="none" contype="0" conaffinity="1"/>
      <pin id="{" ".join(str(v) for v in far)}"/>
    </flexcomp>
  </worldbody>
  <actuator><motor name="push" joint="press"/></actuator>
</mujoco>"""
    return mujoco.MjModel.from_xml_string(xml)


@dataclass(frozen=True)
class Probe:
    """A static press: the load, what it did, against the reference, and its cost.

    Attributes:
        force: Applied force (N).
        displacement: The indenter's mean displacement over the last quarter of the hold (m).
        reference: The reference displacement (Hertz's, or ``F H / (E A)``) (m).
        ratio: ``displacement / reference``.
        dof: Degrees of freedom of the model.
        ms_per_step: Wall time of one physics step (ms).
        warnings: MuJoCo warnings raised over the run (ill-conditioning, instability).
        settled: Whether it stopped moving: the means of the last quarter's two halves
            within 0.5% of the displacement. (A stiff contact on a light flex vertex
            chatters about a steady mean: that is ``chatter``, not a drift.)
        chatter: Peak-to-peak wander over the last quarter, a fraction of the
            displacement (0.3% on MuJoCo 4.1 for the flat press, 1.0% on 4.2).
    """

    force: float
    displacement: float
    reference: float
    ratio: float
    dof: int
    ms_per_step: float
    warnings: int
    settled: bool
    chatter: float = 0.0


def _press(m: mujoco.MjModel, forces: tuple[float, ...], ref, hold: float) -> list[Probe]:
    d = mujoco.MjData(m)
    h = float(m.opt.timestep)
    out = []
    for f in forces:
        d.ctrl[0] = f
        t0 = time.perf_counter()
        n = int(round(hold / h))
        mujoco.mj_step(m, d, nstep=n - n // 4)
        xs = []
        for _ in range(n // 4):  # the last quarter: its mean, and how far it wanders
            mujoco.mj_step(m, d)
            xs.append(float(d.qpos[0]))
        ms = (time.perf_counter() - t0) / n * 1e3
        x = float(np.mean(xs)) if np.all(np.isfinite(xs)) else math.nan
        spread = float(np.ptp(xs)) if np.isfinite(x) else math.nan
        half = len(xs) // 2
        drift = abs(float(np.mean(xs[:half]) - np.mean(xs[half:]))) if np.isfinite(x) else math.nan
        out.append(
            Probe(
                force=f,
                displacement=x,
                reference=ref(f),
                ratio=x / ref(f),
                dof=int(m.nv),
                ms_per_step=ms,
                warnings=int(sum(w.number for w in d.warning)),
                settled=bool(drift < 0.005 * abs(x)),
                chatter=spread / abs(x) if x else math.nan,
            )
        )
    return out


def indentation(
    block: FlexBlock,
    forces: tuple[float, ...],
    *,
    timestep: float = 0.002,
    hold: float = 0.6,
    integrator: str = "discrete",
) -> list[Probe]:
    """The tip sphere pressed into the block's face at each force in turn, against Hertz."""
    r = block.tip_radius
    sphere = (
        f'<geom type="sphere" pos="0 0 {-r!r}" size="{r!r}" mass="0.1" '
        'contype="1" conaffinity="0"/>'
    )
    m = _model(block, sphere, timestep, integrator)
    return _press(m, forces, lambda f: hertz_delta(block, f), hold)


def flat_press(
    block: FlexBlock, force: float, *, timestep: float = 0.002, hold: float = 1.0
) -> Probe:
    """A frictionless rigid plate pressing the whole face, against ``F H / (E A)``."""
    wx, wy, H = block.size
    plate = (
        f'<geom type="box" pos="0 0 -0.005" size="{2 * wx!r} {2 * wy!r} 0.005" '
        'mass="0.1" contype="1" conaffinity="0" condim="1"/>'
    )
    ea_h = block.young * 4.0 * wx * wy / H
    return _press(_model(block, plate, timestep), (force,), lambda f: f / ea_h, hold)[0]
