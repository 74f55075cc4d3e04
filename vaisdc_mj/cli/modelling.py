"""Build design models from the plant (linearize, identify), and export the plant's MJCF."""

from __future__ import annotations

import argparse
from collections.abc import Callable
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
from vaisdc_mj.cli.output import prepare_out, provenance, say


def add_commands(sub: Any) -> dict[str, Callable[[argparse.Namespace], int]]:
    """Add this group's commands to ``sub``; return their handlers by command name.

    Long: the argparse declarations of three commands (a list of options, no logic).
    """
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
        li.add_argument(
            "--config",
            dest="plant_config",
            type=path_arg,
            default=None,
            help="a TOML file whose [plant] table sets any chain field (flags override)",
        )
        li.add_argument("--forces", default=None, help="force levels (N), comma-separated")
        li.add_argument("--seed", type=seed_arg, default=0, help="seed of the excitation draws")
        li.add_argument("--out", required=True, type=path_arg, help="output folder")
        li.add_argument(
            "--grid",
            type=grid_size,
            default=200,
            help="forces of the fine grid over the forces' range (controllability margin"
            + (", closed loops" if name == "linearize" else "")
            + "; 0: none)",
        )
        if name == "linearize":
            li.add_argument(
                "--controllers",
                default="lqr,mpc",
                help="controllers, comma-separated, whose closed loops are reported",
            )
            li.add_argument(
                "--save-model",
                action="store_true",
                help="write OUT/full_state_model.json: the plant's full "
                "linearisation over the fine grid, the oracle's design model",
            )
            li.add_argument(
                "--design-model",
                default=None,
                help="design the controllers on this file's model (default: the paper's)",
            )
        else:
            li.add_argument(
                "--order",
                default="4",
                help="4 (the structured model), 2, 5, 8, 11, 14 or 17 (an ARX model of 1-6 lags "
                "in its shift state), or auto (the holdout decides; OUT/order.md)",
            )
            li.add_argument(
                "--vertices",
                default=None,
                help="also identify the chain with one parameter at a time at each value, e.g. "
                "bending_stiffness=0.2:0.3: OUT/design_model.json is then the set (nominal "
                "first), for the LQR's robust design (OUT/robust.md)",
            )
    ex = sub.add_parser(
        "export-model", help="write the compiled MuJoCo scene as one MJCF file plain MuJoCo loads"
    )
    chain_options(ex)
    ex.add_argument(
        "--config",
        dest="plant_config",
        type=path_arg,
        default=None,
        help="a TOML file whose [plant] table sets any chain field (flags override)",
    )
    ex.add_argument("--out", required=True, type=path_arg, help="the MJCF file to write (.xml)")
    return {
        "linearize": _cmd_linearize,
        "identify": _cmd_identify,
        "export-model": _cmd_export_model,
    }


def _cmd_export_model(args: argparse.Namespace) -> int:
    from pathlib import Path

    from vaisdc_mj.model.errors import ConfigError
    from vaisdc_mj.sim.plants import plant_options
    from vaisdc_mj.sim.plants.mujoco_model import build_model, mjcf_hash, standalone_mjcf

    out = Path(args.out)
    if out.suffix != ".xml":
        raise ConfigError(f"--out {str(out)!r}; expected a file name ending in .xml")
    if out.is_dir():
        raise ConfigError(f"--out {str(out)!r} is a folder; expected an MJCF file name")
    settings = plant_options("mujoco", plant_table(args), chain_table(args))
    chain = build_model(settings)  # (every setting checked before anything is written)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(standalone_mjcf(chain))
    say(
        f"wrote {out}: N = {chain.segments}, tissue {settings.tissue}, "
        f"generated MJCF sha256 {mjcf_hash(chain)[:12]}"
    )
    return 0


def _cmd_linearize(args: argparse.Namespace) -> int:
    from vaisdc_mj.sim.plants import make_plant, plant_options, require_capability
    from vaisdc_mj.studies.analyses.gap import parse_values
    from vaisdc_mj.studies.designing.linearize import linearize_request, run_linearize
    from vaisdc_mj.studies.runs.experiment import parse_controllers

    require_capability(args.plant, "mjmodel", "linearize")
    forces = parse_values("1,2,3,4" if args.forces is None else args.forces, float, "forces")
    settings = plant_options(args.plant, plant_table(args), chain_table(args))
    req = linearize_request(
        make_plant(args.plant, settings),
        {"kind": args.plant, **plant_table(args), **chain_table(args)},
        forces,
        parse_controllers(args.controllers),
        grid=args.grid,
        save_model=args.save_model,
        design=design_arg(args),
        design_file=args.design_model,
    )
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


def _cmd_identify(args: argparse.Namespace) -> int:
    from vaisdc_mj.sim.plants import plant_options
    from vaisdc_mj.studies.analyses.gap import parse_values
    from vaisdc_mj.studies.designing.identification import identify_request, run_identify
    from vaisdc_mj.studies.designing.identify import IdentifySettings

    kw = {"seed": args.seed}
    if args.forces is not None:
        kw["forces"] = parse_values(args.forces, float, "forces")
    s = IdentifySettings(**kw)
    settings = plant_options(args.plant, plant_table(args), chain_table(args))
    plant_cfg = {"kind": args.plant, **plant_table(args), **chain_table(args)}
    req = identify_request(
        args.plant, settings, plant_cfg, s, order=args.order, vertices=args.vertices, grid=args.grid
    )
    out = prepare_out(args.out)
    provenance(
        out / "provenance.json",
        args,
        {"plant": plant_cfg, "identify": s},
        args.seed,
        chain=settings,
    )
    _, text = run_identify(req, out, say)
    print(text, end="")
    return 0
