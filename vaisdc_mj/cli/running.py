"""Run controllers: compare, evaluate a suite task, render a clip and check it, the registries' list and the controller contract."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vaisdc_mj.cli.options import (
    PHYSICAL,
    chain_options,
    chain_table,
    design_arg,
    number_arg,
    path_arg,
    plant_table,
    pool_options,
    positive_int,
    seed_arg,
)
from vaisdc_mj.cli.output import count_bar, prepare_out, progress_bar, provenance, say
from vaisdc_mj.model.errors import ConfigError


def add_commands(sub: Any) -> dict[str, Callable[[argparse.Namespace], int]]:
    """Add this group's commands to ``sub``; return their handlers by command name."""
    _add_compare(sub)
    _add_evaluate(sub)
    _add_render(sub)
    _add_check_video(sub)
    _add_list(sub)
    _add_check_controller(sub)
    return {
        "compare": _cmd_compare,
        "evaluate": _cmd_evaluate,
        "render": _cmd_render,
        "check-video": _cmd_check_video,
        "list": _cmd_list,
        "check-controller": _cmd_check_controller,
    }


def _add_compare(sub: Any) -> None:
    """The ``compare`` command's options."""
    c = sub.add_parser(
        "compare", help="run controllers on one scenario; metrics, trajectories, figures"
    )
    c.add_argument("--scenario", default=None, help="linear, runout, constant, sinusoidal, impulse")
    c.add_argument("--controllers", default=None, help="comma-separated, e.g. pid,lqr,mpc")
    c.add_argument("--plant", default=None, help="plant kind: paper (default) or mujoco")
    chain_options(c)
    c.add_argument("--out", required=True, type=path_arg, help="output directory")
    c.add_argument("--seed", type=seed_arg, default=None, help="seed of the random draws")
    c.add_argument("--config", type=path_arg, default=None, help="TOML config file")
    c.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    c.add_argument(
        "--duration",
        type=number_arg,
        default=None,
        help="the scenario's length (s); default: the scenario's (10 s for the presets)",
    )
    c.add_argument(
        "--design-model", type=path_arg, default=None, help="design-model file (vaisdc-mj identify)"
    )
    c.add_argument(
        "--sensors",
        default=None,
        help="what the estimating controllers (lqg, lqg-encoder, mpc-kf) read: encoder, chord, "
        "base-moment, curvature-1, curvature-2, curvature-3 (these need a design model "
        "identified from the plant), touch (the force, always read)",
    )


def _add_evaluate(sub: Any) -> None:
    """The ``evaluate`` command's options."""
    e = sub.add_parser("evaluate", help="evaluate a controller as a policy on a suite task")
    e.add_argument("--task", required=True, help="DOMAIN/TASK, e.g. soft_tool/runout_force")
    e.add_argument("--controller", default=None, help="a controller name or 'random'")
    e.add_argument(
        "--controllers", default=None, help="several, comma-separated, on the same episode seeds"
    )
    e.add_argument(
        "--episodes",
        type=positive_int,
        default=100,
        help="episodes per controller, the same seeds for each",
    )
    e.add_argument("--seed", type=seed_arg, default=0, help="seed of the episodes' draws")
    chain_options(e)
    e.add_argument("--time-limit", type=float, default=None, help="episode length (s)")
    e.add_argument(
        "--randomize",
        default=None,
        help="domain randomisation: name=kind:lo:hi,... (kinds uniform, loguniform; "
        "names bending_stiffness, damping_ratio, tissue_stiffness, tissue_damping, "
        "tissue_friction, force_scale), drawn per episode",
    )
    e.add_argument(
        "--design-model", type=path_arg, default=None, help="design-model file (identify)"
    )
    pool_options(e, "one episode at a time through the dm_control environment (same results)")
    e.add_argument("--out", required=True, type=path_arg, help="output folder")


def _add_render(sub: Any) -> None:
    """The ``render`` command's options."""
    v = sub.add_parser("render", help="side-by-side mp4 of controllers on the MuJoCo plant")
    v.add_argument("--scenario", default="runout", help="scenario preset (vaisdc-mj list)")
    v.add_argument(
        "--controllers", default="pid,mpc", help="controllers, comma-separated: one panel each"
    )
    v.add_argument("--plant", default="mujoco", help="mujoco (videos need the MuJoCo plant)")
    chain_options(v)
    v.add_argument(
        "--config",
        dest="plant_config",
        type=path_arg,
        default=None,
        help="a TOML file whose [plant] table sets any chain field (flags override)",
    )
    v.add_argument("--width", type=int, default=480, help="panel width (px)")
    v.add_argument("--height", type=int, default=360, help="panel height (px)")
    v.add_argument("--fps", type=float, default=30.0, help="frames per second")
    v.add_argument("--duration", type=float, default=None, help="seconds to show (default: all)")
    v.add_argument("--camera", default="side", help="camera: side, overview or oblique")
    v.add_argument(
        "--seed",
        type=seed_arg,
        default=None,
        help="seed of the random draws (default: the scenario's own)",
    )
    v.add_argument("--preview", type=path_arg, default=None, help="also write a PNG strip here")
    v.add_argument(
        "--out",
        type=path_arg,
        default=Path("renders/disturbance.mp4"),
        help="the mp4 file (a FILE.json sidecar beside it)",
    )
    v.add_argument(
        "--design-model", type=path_arg, default=None, help="design-model file for every panel"
    )


def _add_check_video(sub: Any) -> None:
    """The ``check-video`` command's options."""
    k = sub.add_parser(
        "check-video",
        help="check an mp4: frames, duration, size, not constant (expected values from the "
        "sidecar FILE.json that render writes, unless given)",
    )
    k.add_argument("path", type=path_arg, help="the mp4 file")
    k.add_argument("--frames", type=positive_int, default=None, help="expected frames")
    k.add_argument("--width", type=positive_int, default=None, help="expected width (px)")
    k.add_argument("--height", type=positive_int, default=None, help="expected height (px)")
    k.add_argument("--fps", type=float, default=None, help="expected frame rate")


def _add_list(sub: Any) -> None:
    """The ``list`` command's options."""
    sub.add_parser(
        "list", help="list the registries: controllers, plants, design models, scenarios, tasks"
    )


def _add_check_controller(sub: Any) -> None:
    """The ``check-controller`` command's options."""
    cc = sub.add_parser(
        "check-controller",
        help="run the controller contract's checks on a registered controller (a plug-in's)",
    )
    cc.add_argument("controller", help="a name from `vaisdc-mj list`")
    cc.add_argument(
        "--duration", type=float, default=1.0, help="closed-loop runs' length, s (default 1)"
    )


def _cmd_compare(args: argparse.Namespace) -> int:
    from vaisdc_mj.model.configtools import load_toml
    from vaisdc_mj.studies.runs.experiment import (
        check_controllers,
        compare_summary,
        config_from_mapping,
        parse_controllers,
        run_compare,
        with_duration,
    )

    data = load_toml(args.config) if args.config else {}
    ctrls = None if args.controllers is None else parse_controllers(args.controllers)
    scenario = args.scenario
    if scenario is None and "scenario" not in data:
        scenario = "linear"
    cfg = config_from_mapping(
        data,
        scenario=scenario,
        controllers=ctrls,
        seed=args.seed,
        plant=args.plant,
        plant_overrides=chain_table(args),
        design_model_file=args.design_model,
    )
    if args.sensors is not None:
        cfg = with_sensors(cfg, data, args, scenario)
    cfg = with_duration(cfg, args.duration)
    check_controllers(cfg)  # (before any write)
    out = prepare_out(args.out)
    provenance(
        out / "provenance.json", args, cfg.to_dict(), cfg.scenario.seed, chain=cfg.plant_settings
    )
    metrics, _ = run_compare(cfg, out, figures=not args.no_figures, progress=say)
    print(compare_summary(metrics))
    print(f"wrote {out / 'metrics.json'}")
    return 0


def with_sensors(
    cfg: Any, data: dict[str, Any], args: argparse.Namespace, scenario: str | None
) -> Any:
    """``cfg`` with ``--sensors`` set on its estimating controllers (refused if none)."""
    # --sensors for every estimating controller of the run, each built once here: a bad
    # or unobservable sensor set is a one-line error before anything is written.
    from vaisdc_mj.controllers import CONTROLLERS, Estimated
    from vaisdc_mj.model.configtools import split_list
    from vaisdc_mj.studies.runs.experiment import config_controller, config_from_mapping, make_plant

    sensors = list(split_list("--sensors", args.sensors))
    est = [n for n in cfg.controllers if CONTROLLERS[n].cls is Estimated]
    if not est:
        raise ConfigError(
            f"--sensors {args.sensors!r} is for the estimating controllers "
            f"({', '.join(n for n, v in CONTROLLERS.items() if v.cls is Estimated)}); none is run"
        )
    table = data.get("controllers", {})
    table = {} if isinstance(table, list) else dict(table)
    for n in est:
        table[n] = {**dict(table.get(n, {})), "kalman": {"sensors": sensors}}
    cfg = config_from_mapping(
        {**data, "controllers": table},
        scenario=scenario,
        controllers=tuple(cfg.controllers),
        seed=args.seed,
        plant=args.plant,
        plant_overrides=chain_table(args),
        design_model_file=args.design_model,
    )
    plant = make_plant(cfg)
    for n in est:
        config_controller(cfg, n, plant)
    return cfg


def _cmd_evaluate(args: argparse.Namespace) -> int:
    import os

    from vaisdc_mj.studies.runs.evaluate import (
        EVALUATION_FILES,
        EvaluationRequest,
        evaluation_summary,
        run_evaluation,
    )

    req = EvaluationRequest(
        task=args.task,
        controllers=_evaluated(args),
        episodes=args.episodes,
        seed=args.seed,
        task_kwargs=_task_kwargs(args),
        design=design_arg(args),
        workers=args.workers or os.cpu_count() or 1,
        scheduler=args.scheduler,
        batch=not args.no_batch,
    )
    req.check()
    out = prepare_out(args.out)
    for name in EVALUATION_FILES:  # no earlier result beside this one's provenance
        (out / name).unlink(missing_ok=True)
    provenance(out / "provenance.json", args, req.config(), args.seed, chain=req.chain())
    step = progress_bar(len(req.controllers) * args.episodes, "episodes")
    res = run_evaluation(
        req, out, lambda n, k, r: step(f"{n} episode {k}/{args.episodes}: return {r:.2f}")
    )
    print(evaluation_summary(res))
    print(f"wrote {out / 'evaluation.json'} and {out / 'performance_profile.png'}")
    return 0


def _evaluated(args: argparse.Namespace) -> tuple[str, ...]:
    # --controller NAME or --controllers A,B (one of them), none empty.
    from vaisdc_mj.model.configtools import split_list

    if (args.controller is None) == (args.controllers is None):
        raise ConfigError("give --controller NAME or --controllers A,B,...")
    text = args.controller if args.controllers is None else args.controllers
    names = split_list("--controllers", text)
    if not names:
        raise ConfigError(f"--controllers {text!r} names no controller")
    return names


def _task_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    # The task factory's arguments: the chain's own, its physical values as chain={...}.
    from vaisdc_mj.model.errors import check_positive

    kwargs = chain_table(args)
    physical = {k: kwargs.pop(k) for k in PHYSICAL if k in kwargs}
    if physical:
        kwargs["chain"] = physical
    if args.time_limit is not None:
        kwargs["time_limit"] = check_positive("--time-limit", args.time_limit)
    if args.randomize is not None:
        from vaisdc_mj.sim.randomize import parse_randomization

        kwargs["randomize"] = parse_randomization(args.randomize)
    return kwargs


def _cmd_render(args: argparse.Namespace) -> int:
    import time

    from vaisdc_mj.media.render import RenderSettings, render_video, video_job, video_record
    from vaisdc_mj.sim.gl import require_backend
    from vaisdc_mj.sim.plants import plant_options, require_capability
    from vaisdc_mj.studies.runs.experiment import parse_controllers

    require_capability(args.plant, "mjmodel", "render")
    settings = RenderSettings(
        width=args.width,
        height=args.height,
        fps=args.fps,
        camera=args.camera,
        duration=args.duration,
    )
    chain = plant_options(args.plant, plant_table(args), chain_table(args))
    job, checked = video_job(
        args.scenario,
        parse_controllers(args.controllers),
        chain,
        settings,
        seed=args.seed,
        design=design_arg(args),
        out=args.out,
        preview=args.preview,
    )  # every input, before any output
    backend, auto = require_backend()
    say(f"GL backend: {backend} ({'auto-selected' if auto else 'from MUJOCO_GL'})")
    t0 = time.perf_counter()
    path, frames = render_video(
        job, args.out, args.preview, progress=say, frames_done=count_bar("frames"), checked=checked
    )
    v = video_record(frames, settings)
    provenance(
        path.with_suffix(".json"),
        args,
        {**job.to_dict(), "backend": backend},
        args.seed,
        {"video": v},
        chain=chain,
    )
    clip = f"{v['frames']} frames, {v['width']}x{v['height']}, {v['fps']:g} fps"
    print(
        f"wrote {path}: {clip}, {v['frames'] / v['fps']:.2f} s, backend {backend}, "
        f"{time.perf_counter() - t0:.1f} s wall"
    )
    return 0


def _cmd_check_video(args: argparse.Namespace) -> int:
    from vaisdc_mj.media.videocheck import check_video
    from vaisdc_mj.model.errors import check_positive

    want = {k: getattr(args, k) for k in ("frames", "width", "height", "fps")}
    if any(v is None for v in want.values()):
        side = args.path.with_suffix(".json")
        try:
            video = json.loads(side.read_text())["video"]
        except (OSError, ValueError, KeyError, TypeError):
            absent = ", ".join(f"--{k}" for k, v in want.items() if v is None)
            raise ConfigError(
                f"give {absent}, or keep the sidecar {str(side)!r} that render writes "
                "(it has no readable 'video' record)"
            ) from None
        want = {k: video[k] if v is None else v for k, v in want.items()}
    check_positive("--fps", want["fps"])
    print(check_video(args.path, **want))
    return 0


def _cmd_list(args: argparse.Namespace) -> int:
    # Names and descriptions only: nothing a built-in entry needs is imported.
    from vaisdc_mj.controllers import CONTROLLERS
    from vaisdc_mj.model.vocabulary import DESIGN_KINDS
    from vaisdc_mj.sim.plants import PLANTS
    from vaisdc_mj.sim.presets import SCENARIOS
    from vaisdc_mj.sim.suite import DOMAINS, task_names

    print("controllers:")
    for n in CONTROLLERS:
        print(f"  {n:18s} {CONTROLLERS.describe(n)}")
    print("plants:")
    for n in PLANTS:
        print(f"  {n:18s} {PLANTS.describe(n)}")
    print("design models: " + ", ".join(DESIGN_KINDS))
    print("scenarios: " + ", ".join(SCENARIOS))
    print("suite tasks: " + ", ".join(f"{d}/{t}" for d in DOMAINS for t in task_names(d)))
    return 0


def _cmd_check_controller(args: argparse.Namespace) -> int:
    from vaisdc_mj.model.errors import check_positive
    from vaisdc_mj.sim.conformance import check_controller

    check_positive("--duration", args.duration)
    report = check_controller(args.controller, duration=args.duration)
    print(report.text())
    return 0 if report.passed else 1
