"""The studies: the main job (report), the claims audit, the gap, sensing, envelopes, the PID tuning."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vaisdc_mj.cli.options import (
    chain_options,
    chain_table,
    check_env,
    design_arg,
    env_option,
    int_in,
    number_arg,
    path_arg,
    plant_table,
    positive_int,
    seed_arg,
)
from vaisdc_mj.cli.output import prepare_out, provenance, runs_progress, say, stages
from vaisdc_mj.model.errors import ConfigError


def add_commands(sub: Any) -> dict[str, Callable[[argparse.Namespace], int]]:
    """Add this group's commands to ``sub``; return their handlers by command name."""
    _add_claims(sub)
    _add_report(sub)
    _add_tune_pid(sub)
    _add_gap(sub)
    _add_sensing(sub)
    _add_envelope(sub)
    return {
        "claims": _cmd_claims,
        "report": _cmd_report,
        "tune-pid": _cmd_tune_pid,
        "gap": _cmd_gap,
        "sensing": _cmd_sensing,
        "envelope": _cmd_envelope,
    }


def _add_claims(sub: Any) -> None:
    """The ``claims`` command's options."""
    a = sub.add_parser("claims", help="audit the paper's headline claims on the paper model")
    a.add_argument("--out", required=True, type=path_arg, help="output folder")
    a.add_argument(
        "--seed",
        type=seed_arg,
        default=None,
        help="seed of the random draws (default: the scenario's own)",
    )
    a.add_argument(
        "--vae", type=path_arg, default=None, help="VAE checkpoint: adds the VAE-MPC rows"
    )
    a.add_argument(
        "--data", type=path_arg, default=None, help="its dataset (for the Table 2 counterpart)"
    )
    a.add_argument(
        "--mlp", type=path_arg, default=None, help="an MLP checkpoint: the amortized reference"
    )


def _add_report(sub: Any) -> None:
    """The ``report`` command's options."""
    r = sub.add_parser("report", help="the main job: comparison, figures and claims report")
    r.add_argument("--out", type=path_arg, default=Path("results/report"), help="output folder")
    r.add_argument(
        "--seed",
        type=seed_arg,
        default=None,
        help="seed of the random draws (default: the scenario's own)",
    )


def _add_tune_pid(sub: Any) -> None:
    """The ``tune-pid`` command's options."""
    t = sub.add_parser("tune-pid", help="rerun the fair PID tuning (about a minute)")
    t.add_argument("--out", type=path_arg, default=None, help="JSON record (default: print only)")
    t.add_argument(
        "--max-evals", type=positive_int, default=600, help="objective evaluations of the search"
    )


def _add_gap(sub: Any) -> None:
    """The ``gap`` command's options.

    Long: the argparse declarations of the gap command's options (no logic).
    """
    gp = sub.add_parser("gap", help="sim-to-model gap: paper plant against MuJoCo variants")
    gp.add_argument("--scenario", default="runout", help="scenario preset")
    gp.add_argument("--plant", default="mujoco", help="a plant with chain variants (mujoco)")
    gp.add_argument("--controllers", default="pid,lqr,mpc", help="controllers, comma-separated")
    gp.add_argument("--segments", default="1,2,5,10,20", help="chain segments N, comma-separated")
    gp.add_argument(
        "--stiffness", default=None, help="base hinge stiffness values, comma-separated"
    )
    gp.add_argument("--tissue-stiffness", default=None, help="tissue stiffness values (N/m)")
    gp.add_argument("--friction", default=None, help="tip-tissue friction values")
    gp.add_argument(
        "--tissue", default="axial", help="tissue rungs, comma-separated: axial, fixed, ideal"
    )
    env_option(gp)
    gp.add_argument("--base", default=None, help="base hinges, comma-separated: clamped, free")
    gp.add_argument(
        "--model",
        type=path_arg,
        default=None,
        help="your own tool MJCF for every variant (default: the package's)",
    )
    gp.add_argument(
        "--design-model", type=path_arg, default=None, help="design every controller on this file"
    )
    gp.add_argument(
        "--close",
        action="store_true",
        help="also identify, redesign and rerun: gap.json, gap closed",
    )
    gp.add_argument(
        "--transfer",
        action="store_true",
        help="with --close: each plant's redesign on every plant (the paper plant and each "
        "variant) over 8 seeds, IAE IQM with 95%% intervals: transfer.json",
    )
    gp.add_argument(
        "--bound",
        action="store_true",
        help="with --close: each variant's clairvoyant bound (the least J found on the plant "
        "for the known force, minutes per variant and scenario) and every row's J in three parts",
    )
    gp.add_argument(
        "--preview",
        default=None,
        help="with --close: the redesigned MPC that sees the force ahead, over these horizons "
        "(steps, comma-separated, or whole: the run), in J and IAE: gap_preview.json",
    )
    gp.add_argument(
        "--order",
        default="4",
        help="with --close: the redesign's model order (identify --order: 4, 2, 5, 8, 11, 14, "
        "17 or auto; other than 4 for lqr only)",
    )
    gp.add_argument(
        "--seed",
        type=seed_arg,
        default=None,
        help="seed of the random draws (default: the scenario's own)",
    )
    gp.add_argument(
        "--duration",
        type=number_arg,
        default=None,
        help="every run's length (s); default: the scenario preset's",
    )
    gp.add_argument(
        "--workers", type=positive_int, default=None, help="local processes (default: cores)"
    )
    gp.add_argument("--out", required=True, type=path_arg, help="output folder")


def _add_sensing(sub: Any) -> None:
    """The ``sensing`` command's options."""
    se = sub.add_parser(
        "sensing", help="estimation gap and sensor selection: LQR on full state against LQG"
    )
    chain_options(se)
    se.add_argument(
        "--config",
        dest="plant_config",
        type=path_arg,
        default=None,
        help="a TOML file whose [plant] table sets any chain field (flags override)",
    )
    se.add_argument("--scenario", default="runout", help="scenario preset")
    se.add_argument("--seeds", type=int_in(2), default=8, help="seeded scenarios")
    se.add_argument(
        "--design-model",
        type=path_arg,
        default=None,
        help="also the redesigned controllers, on this file's model",
    )
    se.add_argument(
        "--oracle",
        type=path_arg,
        default=None,
        help="also the oracle: LQR and LQG on this full-state model "
        "(linearize --save-model; the chain's own full linearisation)",
    )
    se.add_argument(
        "--duration",
        type=number_arg,
        default=None,
        help="every run's length (s); default: the scenario preset's",
    )
    se.add_argument(
        "--noise",
        default="assumed",
        help="the filters' noise models, comma-separated: assumed (the defaults), identified "
        "(fitted per sensor set to a calibration run, seed 1000; needs --design-model)",
    )
    se.add_argument(
        "--workers", type=positive_int, default=None, help="local processes (default: cores)"
    )
    env_option(se)
    se.add_argument("--out", required=True, type=path_arg, help="output folder")


def _add_envelope(sub: Any) -> None:
    """The ``envelope`` command's options."""
    ev = sub.add_parser(
        "envelope", help="stability envelopes: force slope, runout jump, noise, delay"
    )
    ev.add_argument("--controllers", default="pid,lqr,mpc", help="controllers, comma-separated")
    ev.add_argument("--plant", default="paper", help="paper or mujoco")
    chain_options(ev)
    ev.add_argument(
        "--config",
        dest="plant_config",
        type=path_arg,
        default=None,
        help="a TOML file whose [plant] table sets any chain field (flags override)",
    )
    ev.add_argument("--iterations", type=int_in(1, 60), default=8, help="bisection steps")
    ev.add_argument(
        "--duration",
        type=number_arg,
        default=None,
        help="every search's run length (s); default: 10 s (the jump search 6 s, "
        "the runout search the preset's)",
    )
    ev.add_argument(
        "--seeds",
        type=int_in(0, 1000),
        default=0,
        help="randomised searches per controller (0: one, fixed)",
    )
    ev.add_argument(
        "--design-model", type=path_arg, default=None, help="design-model file (identify)"
    )
    ev.add_argument(
        "--no-batch", action="store_true", help="MuJoCo runs one at a time (same envelopes)"
    )
    ev.add_argument("--out", required=True, type=path_arg, help="output folder")


def _cmd_claims(args: argparse.Namespace) -> int:
    from vaisdc_mj.studies.analyses.claims import audit, check_audit_inputs, claims_markdown

    check_audit_inputs(args.vae, args.data, args.mlp)  # (before any write)
    out = prepare_out(args.out)
    provenance(out / "provenance.json", args, {"vae": args.vae, "data": args.data}, args.seed)
    rows = audit(out, seed=args.seed, progress=say, vae=args.vae, data=args.data, mlp=args.mlp)
    print(claims_markdown(rows), end="")
    print(f"wrote {out / 'claims.json'} and {out / 'claims.md'}")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from vaisdc_mj.studies.report import make_report

    out = prepare_out(args.out)
    provenance(out / "provenance.json", args, {"out": args.out}, args.seed)
    from vaisdc_mj.studies.report import STAGES

    path = make_report(out, seed=args.seed, progress=say, stage=stages(len(STAGES)))
    print(f"wrote {path}")
    return 0


def _cmd_tune_pid(args: argparse.Namespace) -> int:
    from vaisdc_mj.model.provenance import write_json
    from vaisdc_mj.studies.designing.tuning import tune_pid

    def prog(i: int, v: float) -> None:
        if i % 25 == 0:
            say(f"evaluation {i}: objective {v:.2f}")

    if args.out:
        from vaisdc_mj.model.errors import check_can_create

        if args.out.suffix != ".json":
            raise ConfigError(f"--out {str(args.out)!r} must end in .json")
        check_can_create(args.out, "--out")  # (before the search, minutes of it)
        prepare_out(args.out.parent)
    rec = tune_pid(max_evals=args.max_evals, progress=prog)
    if args.out:
        write_json(args.out, rec)
        print(f"wrote {args.out}")
    print(json.dumps({"objective": rec["objective"], "gains": rec["gains"]}, indent=2))
    return 0


def _cmd_gap(args: argparse.Namespace) -> int:
    import os

    from vaisdc_mj.studies.analyses.gap import gap_request, run_gap

    text = {
        k: getattr(args, k)
        for k in (
            "scenario",
            "controllers",
            "segments",
            "plant",
            "tissue",
            "base",
            "stiffness",
            "tissue_stiffness",
            "friction",
            "close",
            "transfer",
            "order",
            "seed",
            "duration",
            "bound",
            "preview",
        )
    }
    req = gap_request(
        **text,
        design_file=None if args.design_model is None else str(args.design_model),
        model=None if args.model is None else str(args.model),
    )
    check_env(args.out / "gap.sqlite", args)
    out = prepare_out(args.out)
    provenance(out / "provenance.json", args, req.config(), args.seed)
    path = run_gap(
        req,
        out,
        workers=args.workers or os.cpu_count() or 1,
        progress=say,
        step=runs_progress(),
        allow_env_change=args.allow_env_change,
    )
    print(path.read_text(), end="")
    print(f"wrote {path}")
    return 0


def _cmd_sensing(args: argparse.Namespace) -> int:
    import os

    from vaisdc_mj.studies.analyses.sensing import check_noise, sensing_runs, sensing_study

    plant = {"kind": "mujoco", **plant_table(args), **chain_table(args)}
    design = None if args.design_model is None else str(args.design_model)
    oracle = None if args.oracle is None else str(args.oracle)
    seeds = tuple(range(args.seeds))
    noise = check_noise(args.noise.split(","), design, oracle)  # (checked first)
    sensing_runs(plant, args.scenario, seeds, design, oracle, args.duration)
    check_env(args.out / "sensing.sqlite", args)
    out = prepare_out(args.out)
    config = {
        "plant": plant,
        "scenario": args.scenario,
        "seeds": args.seeds,
        "design_model": design,
        "oracle": oracle,
        "duration": args.duration,
        "noise": list(noise),
    }
    provenance(out / "provenance.json", args, config, None)
    path, _ = sensing_study(
        plant,
        out,
        scenario=args.scenario,
        seeds=seeds,
        design_file=design,
        oracle_file=oracle,
        workers=args.workers or os.cpu_count() or 1,
        step=runs_progress(),
        allow_env_change=args.allow_env_change,
        duration=args.duration,
        noise=noise,
    )
    print(path.read_text(), end="")
    print(f"wrote {path}")
    return 0


def _cmd_envelope(args: argparse.Namespace) -> int:
    from vaisdc_mj.sim.plants import plant_options
    from vaisdc_mj.studies.analyses.envelope import (
        check_envelopes,
        plant_envelopes,
        write_envelopes,
    )
    from vaisdc_mj.studies.runs.experiment import parse_controllers

    names = parse_controllers(args.controllers)
    settings = plant_options(args.plant, plant_table(args), chain_table(args))
    design = design_arg(args)
    check_envelopes(names, args.plant, settings, design, args.duration)
    out = prepare_out(args.out)
    config = {
        "controllers": names,
        "plant": args.plant,
        "plant_settings": settings,
        "iterations": args.iterations,
        "design_model": args.design_model,
        "seeds": args.seeds,
        "duration": args.duration,
    }
    provenance(out / "provenance.json", args, config, None, chain=settings)
    title, res = plant_envelopes(
        names,
        args.plant,
        settings,
        args.iterations,
        progress=say,
        design=design,
        seeds=args.seeds,
        batch=not args.no_batch,
        duration=args.duration,
    )
    print(write_envelopes(out, title, res, config), end="")
    return 0
