"""The ``identify`` study: a design model from the plant's data, and what it says.

One request (`identify_request`, checked before any write) and one run
(`run_identify`): the model identified (4 states, an ARX model of a chosen or
automatic order, or a set of models at parameter vertices with its robust design),
its observability per sensor set, its controllability margin over a fine grid, and
each force node's fit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.model.provenance import code_revision, config_hash, versions, write_json, write_text
from vaisdc_mj.sim.plants import make_plant
from vaisdc_mj.studies.designing.identify import (
    IdentifySettings,
    check_order,
    identify,
    identify_order,
)

__all__ = ["IdentifyRequest", "identify_request", "run_identify"]


@dataclass(frozen=True)
class IdentifyRequest:
    """One ``identify`` run, decoded and checked.

    Attributes:
        plant_kind: A registered plant kind.
        settings: Its settings.
        plant_config: Its ``[plant]`` table (kind and fields), for the model's meta.
        identify: The excitation and fit settings.
        order: ``"4"``, another order, or ``"auto"`` (checked by `check_order`).
        members: With ``--vertices``: each member's label and chain settings.
        grid: Forces of the controllability margin's fine grid (0: none).
    """

    plant_kind: str
    settings: Any
    plant_config: dict[str, Any]
    identify: IdentifySettings
    order: Any = "4"
    members: list[tuple[str, Any]] | None = None
    grid: int = 200


def identify_request(
    plant_kind: str,
    settings: Any,
    plant_config: dict[str, Any],
    identify_settings: IdentifySettings,
    *,
    order: str = "4",
    vertices: str | None = None,
    grid: int = 200,
) -> IdentifyRequest:
    """Check the request: the order, the plant and its forces, the vertices' members."""
    checked = check_order(order, identify_settings)
    plant = make_plant(plant_kind, settings)  # bad settings fail before any run
    if plant_kind == "mujoco":
        plant.check_forces(identify_settings.forces)
    members = None
    if vertices is not None:
        from vaisdc_mj.studies.designing.robust_study import parse_vertices, vertex_settings

        if plant_kind != "mujoco":
            raise ConfigError(
                f"--vertices needs the mujoco plant (its chain's parameters); got {plant_kind!r}"
            )
        if order != "4":
            raise ConfigError(f"--vertices makes a set of 4-state models; got --order {order}")
        members = vertex_settings(settings, parse_vertices(vertices))
    return IdentifyRequest(
        plant_kind, settings, dict(plant_config), identify_settings, checked, members, grid
    )


def run_identify(
    req: IdentifyRequest, out: Path, progress: Callable[[str], None] | None = None
) -> tuple[Path, str]:
    """Identify, write the model (``design_model.json``) and its reports into ``out``.

    Returns the model's path and the text the command prints.
    """
    from vaisdc_mj.model.design_files import save_design_model

    say = progress or (lambda _m: None)
    cfg = req.plant_config
    meta = {
        "plant": cfg,
        "plant_hash": config_hash(cfg),
        "seed": req.identify.seed,
        "versions": versions(),
        "code": code_revision(),
    }
    text: list[str] = []

    def build() -> Any:
        return make_plant(req.plant_kind, req.settings)

    if req.members:
        model = _vertices(req, meta, out, say, text)
    elif str(req.order) == "4":
        model = identify(build, req.identify, meta, progress=say)
    else:
        from vaisdc_mj.studies.designing.identify import order_markdown

        model, table = identify_order(build, req.order, req.identify, meta, progress=say)
        write_json(out / "order.json", table)
        write_text(out / "order.md", order_markdown(table))
        text.append(order_markdown(table))
    path = save_design_model(model, out / "design_model.json")
    if model.n_states == 4:  # (an ARX model's fit is its order table)
        text.append(_observability(model, out))
        text.extend(_margin_and_fit(model, req.grid, out))
    text.append(f"wrote {path}\n")
    return path, "".join(t if t.endswith("\n") else t + "\n" for t in text)


def _vertices(req: IdentifyRequest, meta: dict, out: Path, say: Callable, text: list) -> Any:
    # Each member identified with the same excitation; the set; its robust design's report.
    from vaisdc_mj.studies.designing.robust_study import (
        identify_set,
        robust_markdown,
        robust_report,
    )

    model = identify_set(req.members, req.plant_config, req.identify, meta, say)
    say("robust LQR: one gain per force over every member")
    report = robust_report(model, req.identify.dt)
    write_json(out / "robust.json", report)
    md = robust_markdown(report)
    write_text(out / "robust.md", md)
    text.append(md)
    return model


def _observability(model: Any, out: Path) -> str:
    # Per sensor set and force node: the identified model's observability (observability.md).
    from vaisdc_mj.studies.designing.linearize import (
        OBSERVER_SETS,
        observability_markdown,
        observability_report,
    )

    names = sorted({s for combo in OBSERVER_SETS for s in combo})
    maps = []
    for f, A in zip(model.forces, model.Ad, strict=True):
        rows = {n: r for n in names if (r := model.output_row(n, float(f))) is not None}
        maps.append((float(f), A, rows))
    seen = observability_report(maps)
    write_json(out / "observability.json", seen)
    md = observability_markdown(seen, f"identified model, {len(maps)} forces")
    write_text(out / "observability.md", md)
    return md


def _margin_and_fit(model: Any, grid: int, out: Path) -> list[str]:
    # The controllability margin over the fine grid (band.json), and each node's fit.
    lines = []
    if grid and len(model.forces) > 1:
        from vaisdc_mj.studies.designing.linearize import model_band

        fine = model_band(model, grid)
        write_json(out / "band.json", fine)
        least = fine["least"]
        lines.append(
            f"controllability margin (PBH) over {len(fine['forces'])} forces: least "
            f"{least['margin']:.3g} at {least['force']:.4g} N, "
            f"{least['below_largest']:.3g}x below the largest"
        )
    for fit in model.meta.get("fit", []):
        res = max(fit["holdout_normalised_residual"].values())
        poles = ", ".join(f"{a:+.3g}{b:+.3g}j" for a, b in fit["poles"][:2])
        lines.append(
            f"f = {fit['force']:g} N: holdout residual {res:.2e}, poles {poles}, "
            f"f_eff {fit['f_eff']:+.3g} N"
        )
    return lines
