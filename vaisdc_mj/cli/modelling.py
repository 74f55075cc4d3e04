"""Build design models from the plant: linearize and identify."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vaisdc_mj.cli.options import (
    chain_options,
    chain_table,
    design_arg,
    grid_size,
    path_arg,
    plant_table,
    seed_arg,
)
from vaisdc_mj.cli.output import prepare_out, provenance, say, write_text
from vaisdc_mj.model.errors import ConfigError


def add_commands(sub: Any) -> dict[str, Callable[[argparse.Namespace], int]]:
    """Add this group's commands to ``sub``; return their handlers by command name."""
    for name, helptext in (
        ("linearize", "linearise the MuJoCo plant: poles, gains, zeros, closed loops"),
        (
            "identify",
            "identify a design model of the plant (4 states, or any order) from excited data",
        ),
    ):
        li = sub.add_parser(name, help=helptext)
        li.add_argument("--plant", default="mujoco", help="mujoco (identify also: paper)")
        chain_options(li)
        li.add_argument("--config", dest="plant_config", type=path_arg, default=None,
                        help="a TOML file whose [plant] table sets any chain field (flags override)")  # fmt: skip
        li.add_argument("--forces", default=None, help="force levels (N), comma-separated")
        li.add_argument("--seed", type=seed_arg, default=0, help="seed of the excitation draws")
        li.add_argument("--out", required=True, type=path_arg, help="output folder")
        li.add_argument(
            "--grid", type=grid_size, default=200,
            help="forces of the fine grid over the forces' range (controllability margin"
            + (", closed loops" if name == "linearize" else "") + "; 0: none)",
        )  # fmt: skip
        if name == "linearize":
            li.add_argument(
                "--controllers",
                default="lqr,mpc",
                help="controllers, comma-separated, whose closed loops are reported",
            )
            li.add_argument("--save-model", action="store_true",
                            help="write OUT/full_state_model.json: the plant's full "
                            "linearisation over the fine grid, the oracle's design model")  # fmt: skip
            li.add_argument("--design-model", default=None,
                            help="design the controllers on this file's model (default: the paper's)")  # fmt: skip
        else:
            li.add_argument(
                "--order", default="4",
                help="4 (the structured model), 2, 5, 8, 11, 14 or 17 (an ARX model of 1-6 lags "
                "in its shift state), or auto (the holdout decides; OUT/order.md)",
            )  # fmt: skip
            li.add_argument(
                "--vertices", default=None,
                help="also identify the chain with one parameter at a time at each value, e.g. "
                "bending_stiffness=0.2:0.3: OUT/design_model.json is then the set (nominal "
                "first), for the LQR's robust design (OUT/robust.md)",
            )  # fmt: skip
    return {"linearize": _cmd_linearize, "identify": _cmd_identify}


def _cmd_linearize(args: argparse.Namespace) -> int:
    from vaisdc_mj.sim.plants import make_plant, plant_options, require_capability
    from vaisdc_mj.studies.experiment import parse_controllers
    from vaisdc_mj.studies.gap import parse_values
    from vaisdc_mj.studies.linearize import linearize_request, run_linearize

    require_capability(args.plant, "mjmodel", "linearize")
    forces = parse_values("1,2,3,4" if args.forces is None else args.forces, float, "forces")
    settings = plant_options(args.plant, plant_table(args), chain_table(args))
    req = linearize_request(
        make_plant(args.plant, settings), {"kind": args.plant, **plant_table(args),
                                           **chain_table(args)},
        forces, parse_controllers(args.controllers), grid=args.grid,
        save_model=args.save_model, design=design_arg(args), design_file=args.design_model,
    )  # fmt: skip
    out = prepare_out(args.out)
    config = {
        "plant": settings,
        "forces": req.forces,
        "controllers": list(req.controllers),
        "grid": args.grid,
        "design_model": args.design_model,
        "save_model": args.save_model,
    }
    provenance(out / "provenance.json", args, config, None, chain=settings)
    print(run_linearize(req, out, say), end="")
    return 0


def _identified_observability(model: Any, out: Path) -> None:
    # Per sensor set and force node: the identified model's observability (observability.md).
    from vaisdc_mj.model.provenance import write_json
    from vaisdc_mj.studies.linearize import (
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
    print(md, end="")


def _vertex_members(args: argparse.Namespace, settings: Any) -> list[tuple[str, Any]] | None:
    # identify --vertices: the members' chain settings, checked before anything is written.
    if args.vertices is None:
        return None
    from vaisdc_mj.studies.robust import parse_vertices, vertex_settings

    if args.plant != "mujoco":
        raise ConfigError(
            f"--vertices needs the mujoco plant (its chain's parameters); got {args.plant!r}"
        )
    if args.order != "4":
        raise ConfigError(f"--vertices makes a set of 4-state models; got --order {args.order}")
    return vertex_settings(settings, parse_vertices(args.vertices))


def _identify_vertices(
    members: list[tuple[str, Any]],
    plant_cfg: dict[str, Any],
    meta: dict[str, Any],
    s: Any,
    out: Path,
) -> Any:
    # Each member identified with the same excitation; the set; its robust design's report.
    from vaisdc_mj.model.provenance import write_json
    from vaisdc_mj.studies.robust import identify_set, robust_markdown, robust_report

    model = identify_set(members, plant_cfg, s, meta, say)
    say("robust LQR: one gain per force over every member")
    report = robust_report(model, s.dt)
    write_json(out / "robust.json", report)
    md = robust_markdown(report)
    write_text(out / "robust.md", md)
    print(md, end="")
    return model


def _cmd_identify(args: argparse.Namespace) -> int:
    from vaisdc_mj.model.design import save_design_model
    from vaisdc_mj.model.provenance import code_revision, config_hash, versions
    from vaisdc_mj.sim.plants import make_plant, plant_options
    from vaisdc_mj.studies.gap import parse_values
    from vaisdc_mj.studies.identify import IdentifySettings, check_order, identify

    kw = {"seed": args.seed}
    if args.forces is not None:
        kw["forces"] = parse_values(args.forces, float, "forces")
    s = IdentifySettings(**kw)
    order = check_order(args.order, s)
    chain = chain_table(args)
    settings = plant_options(args.plant, plant_table(args), chain)
    plant = make_plant(args.plant, settings)  # bad settings fail before any run
    if args.plant == "mujoco":
        plant.check_forces(s.forces)
    members = _vertex_members(args, settings)
    out = prepare_out(args.out)
    plant_cfg = {"kind": args.plant, **plant_table(args), **chain}
    meta = {"plant": plant_cfg, "plant_hash": config_hash(plant_cfg), "seed": args.seed,
            "versions": versions(), "code": code_revision()}  # fmt: skip
    provenance(out / "provenance.json", args, {"plant": plant_cfg, "identify": s}, args.seed,
                chain=settings)  # fmt: skip
    if members:
        model = _identify_vertices(members, plant_cfg, meta, s, out)
    elif args.order == "4":
        model = identify(lambda: make_plant(args.plant, settings), s, meta, progress=say)
    else:
        from vaisdc_mj.model.provenance import write_json
        from vaisdc_mj.studies.identify import identify_order, order_markdown

        model, table = identify_order(lambda: make_plant(args.plant, settings), order, s, meta,
                                      progress=say)  # fmt: skip
        write_json(out / "order.json", table)
        write_text(out / "order.md", order_markdown(table))
        print(order_markdown(table), end="")
    path = save_design_model(model, out / "design_model.json")
    if model.n_states != 4:  # (an ARX model: its fit is the order table)
        print(f"wrote {path}")
        return 0
    _identified_observability(model, out)
    if args.grid and len(model.forces) > 1:
        from vaisdc_mj.model.provenance import write_json
        from vaisdc_mj.studies.linearize import model_band

        fine = model_band(model, args.grid)
        write_json(out / "band.json", fine)
        least = fine["least"]
        print(f"controllability margin (PBH) over {len(fine['forces'])} forces: least "
              f"{least['margin']:.3g} at {least['force']:.4g} N, "
              f"{least['below_largest']:.3g}x below the largest")  # fmt: skip
    for fit in model.meta.get("fit", []):
        res = max(fit["holdout_normalised_residual"].values())
        poles = ", ".join(f"{a:+.3g}{b:+.3g}j" for a, b in fit["poles"][:2])
        print(
            f"f = {fit['force']:g} N: holdout residual {res:.2e}, poles {poles}, f_eff {fit['f_eff']:+.3g} N"
        )
    print(f"wrote {path}")
    return 0
