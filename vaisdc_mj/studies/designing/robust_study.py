"""A robust design over a plant family: identified models at a range's vertices, one LQR.

`identify --vertices bending_stiffness=0.2:0.3` identifies the chain at its own values
(the nominal) and with one parameter at a time set to each listed value (the range's
vertices), and writes them as one `ModelSet`. The LQR designed on that set is the
min-max design of `controllers.robust`: one gain per force for every member. This
module builds the set and reports, per force node of the robust table, each member's
closed-loop spectral radius with the robust gain and with the nominal redesign (the
LQR on the nominal's model alone), and where no gain holds every member (the band
between the members' buckling loads).

Example:
    >>> parse_vertices("bending_stiffness=0.2:0.3")
    {'bending_stiffness': (0.2, 0.3)}
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

from vaisdc_mj.model.design import ModelSet, TabulatedDesignModel, model_set
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.sim.randomize import PARAMETERS

__all__ = [
    "VERTEX_PARAMETERS",
    "parse_vertices",
    "vertex_settings",
    "identify_set",
    "vertex_set",
    "robust_report",
    "robust_markdown",
]

#: The chain parameters a vertex may set (the randomisation's, less the force scale).
VERTEX_PARAMETERS = tuple(p for p in PARAMETERS if p != "force_scale")


def parse_vertices(text: str) -> dict[str, tuple[float, ...]]:
    """``"name=v1:v2,name2=v3"`` (the command line's form) as ``{name: values}``, checked.

    Raises:
        ConfigError: An unknown parameter, a value that is not a finite number, a
            parameter or a value named twice, or nothing named.
    """
    out: dict[str, tuple[float, ...]] = {}
    for item in (p.strip() for p in str(text).split(",")):
        if not item:
            continue
        name, eq, rest = item.partition("=")
        name = name.strip()
        if not eq or not rest.strip():
            raise ConfigError(f"--vertices {item!r}: expected name=value:value")
        if name not in VERTEX_PARAMETERS:
            raise ConfigError(
                f"--vertices: unknown parameter {name!r}; allowed: {', '.join(VERTEX_PARAMETERS)}"
            )
        if name in out:
            raise ConfigError(f"--vertices names {name} twice")
        vals = []
        for v in rest.split(":"):
            try:
                x = float(v)
            except ValueError:
                x = math.nan
            if not math.isfinite(x):
                raise ConfigError(f"--vertices {item!r}: {v.strip()!r} is not a finite number")
            if x in vals:
                raise ConfigError(f"--vertices {item!r} gives {x:g} twice; give each value once")
            vals.append(x)
        out[name] = tuple(vals)
    if not out:
        raise ConfigError(f"--vertices {text!r} names no parameter")
    return out


def vertex_settings(settings: Any, vertices: dict[str, Sequence[float]]) -> list[tuple[str, Any]]:
    """``[(label, ChainSettings)]``: the nominal, then one per vertex value, each checked.

    A value that compiles to the nominal's chain is left out (it is the nominal). A value the chain
    refuses (a negative stiffness, friction on a frictionless rung) is the chain's
    one-line error, named by the vertex.
    """
    from vaisdc_mj.sim.plants.mujoco_model import build_model
    from vaisdc_mj.sim.randomize import episode_fields

    nominal = build_model(settings).model
    members = [("nominal", settings)]
    for name, values in vertices.items():
        for v in values:
            try:
                st = dataclasses.replace(settings, **{name: v})
                same = not episode_fields(nominal, settings, {name: v})  # (compiled alike)
            except ConfigError as e:
                raise ConfigError(f"--vertices {name}={v:g}: {e}") from None
            if not same:
                members.append((f"{name}={v:g}", st))
    if len(members) < 2:
        raise ConfigError("--vertices: every value is the nominal's; a set needs another model")
    return members


def identify_set(
    members: list[tuple[str, Any]],
    plant: dict[str, Any],
    settings: Any,
    meta: dict[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
    known: dict[str, TabulatedDesignModel] | None = None,
) -> ModelSet:
    """The `ModelSet` of ``members`` (`vertex_settings`), each identified alike.

    Args:
        members: ``[(label, ChainSettings)]``, the nominal first.
        plant: The nominal's plant table (a member's adds its vertex value).
        settings: The excitation (`IdentifySettings`), the same for every member.
        meta: What every member's model records (versions, code); each adds its plant.
        progress: Called with a line per member identified.
        known: Members already identified, by label (the nominal of an earlier run).
    """
    from vaisdc_mj.model.provenance import config_hash
    from vaisdc_mj.sim.plants import make_plant
    from vaisdc_mj.studies.designing.identify import identify

    models = []
    for label, st in members:
        if known and label in known:
            models.append(known[label])
            continue
        if progress:
            progress(f"identify: {label}")
        cfg = dict(plant)
        if label != "nominal":
            name, value = label.split("=")
            cfg[name] = float(value)
        m = {k: v for k, v in (meta or {}).items() if k != "source"}
        m |= {"plant": cfg, "plant_hash": config_hash(cfg)}
        models.append(identify(lambda st=st: make_plant("mujoco", st), settings, m))
    vertices = {label: m.meta.get("plant") for (label, _), m in zip(members, models, strict=True)}
    return model_set(models, [n for n, _ in members], {**(meta or {}), "vertices": vertices})


def vertex_set(
    nominal: TabulatedDesignModel,
    vertices: dict[str, Sequence[float]],
    progress: Callable[[str], None] | None = None,
) -> ModelSet:
    """The set of an identified MuJoCo model and its plant's vertices, identified alike.

    The nominal model's file names its plant and seed (``meta``); each vertex is that
    plant with one parameter changed, identified with the same excitation (the
    default `IdentifySettings` at that seed, whose forces must be the nominal's).
    """
    from vaisdc_mj.sim.plants import table_settings
    from vaisdc_mj.studies.designing.identify import IdentifySettings

    plant = dict(nominal.meta.get("plant") or {})
    if plant.get("kind") != "mujoco":
        raise ConfigError(f"a vertex set needs an identified MuJoCo model; got plant {plant!r}")
    s = IdentifySettings(seed=int(nominal.meta.get("seed", 0)))
    if tuple(nominal.forces) != s.forces:
        raise ConfigError(
            f"the nominal model's forces {nominal.forces.tolist()} are not identify's "
            f"{list(s.forces)}: its vertices would be excited differently"
        )
    settings = table_settings(plant, "mujoco")
    members = vertex_settings(settings, vertices)
    return identify_set(members, plant, s, nominal.meta, progress, {"nominal": nominal})


def robust_report(model: ModelSet, dt: float, settings: Any = None) -> dict[str, Any]:
    """Per node of the robust LQR's table: each member's radius, robust and nominal.

    Args:
        model: The set.
        dt: The control period.
        settings: The LQR's settings (`controllers.lqr.LQRSettings`; default its own).

    Returns:
        The members, the nodes (force, robust gain, radii per member with the robust
        gain and with the nominal redesign, whether the node holds every member or gives
        up the base), and the band (the nodes that hold no gain for every member).
    """
    from vaisdc_mj.controllers.lqr import LQR, LQRSettings
    from vaisdc_mj.controllers.riccati import check_weights
    from vaisdc_mj.controllers.robust import closed_loop_radii, robust_table

    s = settings or LQRSettings()
    table = robust_table(model, check_weights(s.Q, s.R, "lqr")[0], s.R, dt)  # (the LQR's)
    nominal = LQR(model.members[0], dt, s)
    nodes = []
    for i, f in enumerate(table.forces):
        mats = [m.discrete(f, dt) for m in model.members]
        nodes.append(
            {
                "force": f,
                "gain": table.K[i].tolist(),
                "robust_radius": closed_loop_radii(table.K[i], mats).tolist(),
                "nominal_radius": closed_loop_radii(nominal.gain(f), mats).tolist(),
                "stabilised": bool(table.stabilised[i]),
                "base_free": bool(table.base_free[i]),
            }
        )
    band = [n["force"] for n in nodes if not n["stabilised"]]
    return {
        "members": list(model.labels),
        "weights": {"Q": list(s.Q), "R": s.R},
        "nodes": nodes,
        "band": [min(band), max(band)] if band else None,
        "nominal_unstable_nodes": sum(max(n["nominal_radius"]) >= 1.0 for n in nodes),
        "robust_unstable_nodes": sum(max(n["robust_radius"]) >= 1.0 for n in nodes),
    }


def robust_markdown(report: dict[str, Any]) -> str:
    """The report as a table: per node, the worst member's radius, robust against nominal."""
    labels = report["members"]
    lines = [
        f"### Robust LQR over {len(labels)} models: {', '.join(labels)}",
        "",
        "| f (N) | robust gain K | robust: radius per member | nominal redesign: radius "
        "per member | robust gain holds |",
        "|---|---|---|---|---|",
    ]
    for n in report["nodes"]:
        k = ", ".join(f"{v:.3g}" for v in n["gain"])
        rob = " / ".join(f"{v:.4f}" for v in n["robust_radius"])
        nom = " / ".join(f"**{v:.4f}**" if v >= 1 else f"{v:.4f}" for v in n["nominal_radius"])
        held = (
            "every member"
            if n["stabilised"]
            else "the bending only (base free)"
            if n["base_free"]
            else "no member"
        )
        lines.append(f"| {n['force']:.3f} | [{k}] | {rob} | {nom} | {held} |")
    band = report["band"]
    lines += [
        "",
        f"Nodes where the nominal redesign leaves a member unstable (radius >= 1, bold): "
        f"{report['nominal_unstable_nodes']} of {len(report['nodes'])}.",
        "No gain holds every member "
        + (
            f"from {band[0]:.3f} to {band[1]:.3f} N (between the members' buckling loads: "
            "below its own a chain needs base gains of one sign, above it of the other); "
            "there the robust gain leaves the base free (no position or rate feedback: its "
            "radius is 1, the base's own integrators) and holds the tool's bending on every "
            "member."
            if band
            else "nowhere on the grid."
        ),
    ]
    return "\n".join(lines) + "\n"
