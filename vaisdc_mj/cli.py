"""The ``vaisdc-mj`` command line.

Every user error (a bad name, value or file) ends with one line on stderr and
exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from vaisdc_mj.errors import ConfigError

__all__ = ["main", "build_parser"]


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"invalid seed {text!r}; expected an integer >= 0"
        ) from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"invalid seed {text!r}; expected an integer >= 0")
    return v


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"invalid value {text!r}; expected an integer >= 1"
        ) from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"invalid value {text!r}; expected an integer >= 1")
    return v


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``vaisdc-mj``."""
    p = argparse.ArgumentParser(
        prog="vaisdc-mj",
        description="Physics-validation testbed for the VAI-SDC deformation controller.",
    )
    sub = p.add_subparsers(dest="command", required=True)

    c = sub.add_parser(
        "compare", help="run controllers on one scenario; metrics, trajectories, figures"
    )
    c.add_argument("--scenario", default=None, help="linear, runout, constant, sinusoidal, impulse")
    c.add_argument("--controllers", default=None, help="comma-separated, e.g. pid,lqr,mpc")
    c.add_argument("--plant", default=None, help="plant kind: paper (default) or mujoco")
    c.add_argument("--segments", type=_positive_int, default=None, help="MuJoCo chain segments N")
    c.add_argument("--tissue", default=None, help="MuJoCo tissue: contact (default) or ideal")
    c.add_argument("--out", required=True, type=Path, help="output directory")
    c.add_argument("--seed", type=_seed, default=None, help="seed of the random draws")
    c.add_argument("--config", type=Path, default=None, help="TOML config file")
    c.add_argument("--no-figures", action="store_true", help="skip the PNG figures")

    a = sub.add_parser("claims", help="audit the paper's headline claims on the paper model")
    a.add_argument("--out", required=True, type=Path)
    a.add_argument("--seed", type=_seed, default=None)
    a.add_argument("--vae", type=Path, default=None, help="VAE checkpoint: adds the VAE-MPC rows")
    a.add_argument(
        "--data", type=Path, default=None, help="its dataset (for the Table 2 counterpart)"
    )

    r = sub.add_parser("report", help="the main job: comparison, figures and claims report")
    r.add_argument("--out", type=Path, default=Path("results/report"))
    r.add_argument("--seed", type=_seed, default=None)

    b = sub.add_parser("bench", help="benchmarks, written as JSON")
    b.add_argument("what", choices=["mpc", "sim", "render", "vae", "sweep"], help="which benchmark")
    b.add_argument("--vae", type=Path, default=None, help="checkpoint for `bench vae`")
    b.add_argument(
        "--out", type=Path, default=None, help="JSON file (default results/bench/WHAT.json)"
    )
    b.add_argument("--repeats", type=_positive_int, default=3)

    t = sub.add_parser("tune-pid", help="rerun the fair PID tuning (about a minute)")
    t.add_argument("--out", type=Path, default=None, help="JSON record (default: print only)")
    t.add_argument("--max-evals", type=_positive_int, default=600)

    e = sub.add_parser("evaluate", help="evaluate a controller as a policy on a suite task")
    e.add_argument("--task", required=True, help="DOMAIN/TASK, e.g. soft_tool/runout_force")
    e.add_argument("--controller", required=True, help="a controller name or 'random'")
    e.add_argument("--episodes", type=_positive_int, default=5)
    e.add_argument("--seed", type=_seed, default=0)
    e.add_argument("--segments", type=_positive_int, default=None, help="chain segments N")
    e.add_argument("--tissue", default=None, help="contact (default) or ideal")
    e.add_argument("--time-limit", type=float, default=None, help="episode length (s)")
    e.add_argument("--out", required=True, type=Path)

    v = sub.add_parser("render", help="side-by-side mp4 of controllers on the MuJoCo plant")
    v.add_argument("--scenario", default="runout")
    v.add_argument("--controllers", default="pid,mpc")
    v.add_argument("--plant", default="mujoco", help="mujoco (videos need the MuJoCo plant)")
    v.add_argument("--segments", type=_positive_int, default=None)
    v.add_argument("--tissue", default=None, help="contact (default) or ideal")
    v.add_argument("--width", type=int, default=480, help="panel width (px)")
    v.add_argument("--height", type=int, default=360, help="panel height (px)")
    v.add_argument("--fps", type=float, default=30.0)
    v.add_argument("--duration", type=float, default=None, help="seconds to show (default: all)")
    v.add_argument("--camera", default="side")
    v.add_argument("--seed", type=_seed, default=None)
    v.add_argument("--preview", type=Path, default=None, help="also write a PNG strip here")
    v.add_argument("--out", type=Path, default=Path("renders/disturbance.mp4"))

    k = sub.add_parser("check-video", help="check an mp4: frames, duration, size, not constant")
    k.add_argument("path", type=Path)
    k.add_argument("--frames", type=_positive_int, required=True)
    k.add_argument("--width", type=_positive_int, required=True)
    k.add_argument("--height", type=_positive_int, required=True)
    k.add_argument("--fps", type=float, required=True)

    ds = sub.add_parser("make-dataset", help="MPC closed-loop data for the VAE")
    ds.add_argument("--out", required=True, type=Path)
    ds.add_argument("--episodes", type=_positive_int, default=80)
    ds.add_argument("--seed", type=_seed, default=0)
    ds.add_argument("--duration", type=float, default=4.0)
    ds.add_argument("--plant", default="paper", help="paper (default) or mujoco")
    ds.add_argument("--segments", type=_positive_int, default=1)

    tv = sub.add_parser("train-vae", help="train the conditional VAE on a dataset")
    tv.add_argument("--data", required=True, type=Path)
    tv.add_argument("--out", required=True, type=Path, help="checkpoint file")
    tv.add_argument("--epochs", type=_positive_int, default=200)
    tv.add_argument("--seed", type=_seed, default=0)
    tv.add_argument("--beta", type=float, default=1e-3)

    sw = sub.add_parser("sweep", help="run a sweep file; results into SQLite (resumable)")
    sw.add_argument("config", type=Path)
    sw.add_argument("--db", required=True, type=Path)
    sw.add_argument(
        "--workers", type=_positive_int, default=None, help="local processes (default: cores)"
    )
    sw.add_argument("--scheduler", default=None, help="Dask scheduler address (HOST:PORT)")

    sr = sub.add_parser("sweep-report", help="export a sweep database: CSV, Parquet, figures")
    sr.add_argument("--db", required=True, type=Path)
    sr.add_argument("--out", required=True, type=Path)

    gp = sub.add_parser("gap", help="sim-to-model gap: paper plant against MuJoCo variants")
    gp.add_argument("--scenario", default="runout")
    gp.add_argument("--controllers", default="pid,lqr,mpc")
    gp.add_argument("--segments", default="1,2,5,10,20")
    gp.add_argument(
        "--stiffness", default=None, help="base hinge stiffness values, comma-separated"
    )
    gp.add_argument("--tissue-stiffness", default=None, help="tissue stiffness values (N/m)")
    gp.add_argument("--friction", default=None, help="tip-tissue friction values")
    gp.add_argument("--tissue", default="contact")
    gp.add_argument("--seed", type=_seed, default=None)
    gp.add_argument("--workers", type=_positive_int, default=None)
    gp.add_argument("--out", required=True, type=Path)

    ev = sub.add_parser(
        "envelope", help="stability envelopes: force slope, runout jump, noise, delay"
    )
    ev.add_argument("--controllers", default="pid,lqr,mpc")
    ev.add_argument("--plant", default="paper", help="paper or mujoco")
    ev.add_argument("--segments", type=_positive_int, default=None)
    ev.add_argument("--tissue", default=None)
    ev.add_argument("--iterations", type=_positive_int, default=8, help="bisection steps")
    ev.add_argument("--out", required=True, type=Path)

    sub.add_parser("list", help="list the controllers, scenarios and suite tasks")
    return p


def _say(msg: str) -> None:
    print(f"[vaisdc-mj] {msg}", file=sys.stderr, flush=True)


def _prepare_out(path: Path) -> Path:
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise ConfigError(f"output directory {str(path)!r} is not writable: {e.strerror}") from None
    return path


def _run(args: argparse.Namespace) -> int:
    if args.command == "list":
        from controllers import CONTROLLERS
        from vaisdc_mj.scenarios import SCENARIOS

        print("controllers:")
        for n, v in CONTROLLERS.items():
            print(f"  {n:18s} {v.description}")
        print("scenarios: " + ", ".join(SCENARIOS))
        from vaisdc_mj.suite import ALL_TASKS

        print("suite tasks: " + ", ".join(f"{d}/{t}" for d, t in ALL_TASKS))
        return 0

    if args.command == "render":
        return _render(args)

    if args.command == "check-video":
        from vaisdc_mj.videocheck import check_video

        report = check_video(
            args.path, frames=args.frames, width=args.width, height=args.height, fps=args.fps
        )
        print(report)
        return 0

    if args.command == "sweep":
        import os

        from vaisdc_mj.sweep import expand, load_sweep, run_sweep

        spec = load_sweep(args.config)
        runs = expand(spec)
        _prepare_out(args.db.parent if str(args.db.parent) else Path("."))
        workers = args.workers or os.cpu_count() or 1
        where = f"Dask scheduler {args.scheduler}" if args.scheduler else f"{workers} local workers"
        _say(f"{len(runs)} runs on {where}")
        counts = run_sweep(runs, args.db, name=spec["name"], workers=workers, scheduler=args.scheduler,
                           progress=lambda k, n, st: _say(f"[{k}/{n}] {st}"))  # fmt: skip
        print(
            f"{args.db}: {counts['done']} done, {counts['failed']} failed, {counts['skipped']} already there"
        )
        return 0

    if args.command == "sweep-report":
        from vaisdc_mj.sweepreport import export

        out = _prepare_out(args.out)
        paths = export(args.db, out)
        print("wrote " + ", ".join(str(p) for p in paths))
        return 0

    if args.command == "gap":
        import os

        from vaisdc_mj.experiment import parse_controllers
        from vaisdc_mj.gap import gap_runs, gap_study
        from vaisdc_mj.scenarios import get_scenario

        get_scenario(args.scenario)

        def values(text, cast, name):
            if text is None:
                return (None,)
            try:
                return tuple(cast(v) for v in text.split(",") if v.strip())
            except ValueError:
                raise ConfigError(f"--{name} {text!r}: expected comma-separated numbers") from None

        runs = gap_runs(
            args.scenario, parse_controllers(args.controllers), values(args.segments, int, "segments"),
            base_stiffness=values(args.stiffness, float, "stiffness"),
            tissue_stiffness=values(args.tissue_stiffness, float, "tissue-stiffness"),
            friction=values(args.friction, float, "friction"), tissue=args.tissue, seed=args.seed,
        )  # fmt: skip
        from vaisdc_mj.sweep import build_run

        for cfg in runs:
            build_run(cfg)
        out = _prepare_out(args.out)
        path = gap_study(runs, out, f"{args.scenario}, {args.tissue}", workers=args.workers or os.cpu_count() or 1,
                         progress=lambda k, n, st: _say(f"[{k}/{n}] {st}"))  # fmt: skip
        print(path.read_text(), end="")
        print(f"wrote {path}")
        return 0

    if args.command == "envelope":
        from vaisdc_mj.envelope import envelope_markdown, run_envelopes
        from vaisdc_mj.experiment import parse_controllers
        from vaisdc_mj.plants import PaperPlant
        from vaisdc_mj.provenance import write_json

        names = parse_controllers(args.controllers)
        if args.plant == "paper":
            if args.segments is not None or args.tissue is not None:
                raise ConfigError("--segments and --tissue apply to --plant mujoco only")

            def make_plant():
                return PaperPlant()

            title = "paper plant"
        elif args.plant == "mujoco":
            from vaisdc_mj.plants.mujoco_model import ChainSettings
            from vaisdc_mj.plants.mujoco_plant import MujocoPlant

            chain = ChainSettings(segments=args.segments, tissue=args.tissue or "contact")
            MujocoPlant(chain)  # checks the settings once, before any run

            def make_plant():
                return MujocoPlant(chain)

            title = f"MuJoCo plant, N = {chain.segments or 'default'}, {chain.tissue}"
        else:
            raise ConfigError(f"unknown plant {args.plant!r}; expected one of: paper, mujoco")
        out = _prepare_out(args.out)
        res = run_envelopes(names, make_plant, args.iterations, progress=_say)
        write_json(out / "envelope.json", {"plant": title, "envelopes": res})
        md = envelope_markdown(res, title)
        (out / "envelope.md").write_text(md)
        print(md, end="")
        return 0

    if args.command == "make-dataset":
        from vaisdc_mj.vae.dataset import DatasetConfig, make_dataset

        cfg = DatasetConfig(episodes=args.episodes, seed=args.seed, duration=args.duration,
                            plant=args.plant, segments=args.segments)  # fmt: skip
        out = _prepare_out(args.out)
        path = make_dataset(cfg, out, progress=lambda k, n: _say(f"episode {k}/{n}"))
        print(f"wrote {path}")
        return 0

    if args.command == "train-vae":
        from vaisdc_mj.vae.dataset import load_dataset
        from vaisdc_mj.vae.figures import plot_loss
        from vaisdc_mj.vae.model import VAEConfig, save_checkpoint, train_vae

        data = load_dataset(args.data)
        cfg = VAEConfig(epochs=args.epochs, seed=args.seed, beta=args.beta)
        _prepare_out(args.out.parent)

        def prog(e: int, n: int, tr: float, va: float) -> None:
            if e == 1 or e % 10 == 0 or e == n:
                _say(f"epoch {e}/{n}: training loss {tr:.4f}, validation loss {va:.4f}")

        ckpt = train_vae(data, cfg, progress=prog)
        save_checkpoint(ckpt, args.out)
        fig = plot_loss(ckpt["history"], args.out.with_suffix(".loss.png"))
        print(f"wrote {args.out} and {fig}")
        return 0

    if args.command == "evaluate":
        from vaisdc_mj.errors import check_positive
        from vaisdc_mj.evaluate import evaluate, split_task
        from vaisdc_mj.provenance import versions, write_json

        domain, task = split_task(args.task)
        kwargs = {}
        if args.segments is not None:
            kwargs["segments"] = args.segments
        if args.tissue is not None:
            kwargs["tissue"] = args.tissue
        if args.time_limit is not None:
            kwargs["time_limit"] = check_positive("--time-limit", args.time_limit)
        out = _prepare_out(args.out)

        def prog(k: int, ret: float) -> None:
            _say(f"episode {k}/{args.episodes}: return {ret:.2f}")

        res, times = evaluate(
            domain, task, args.controller, episodes=args.episodes, seed=args.seed,
            task_kwargs=kwargs, progress=prog,
        )  # fmt: skip
        res["versions"] = versions()
        write_json(out / "evaluation.json", res)
        write_json(out / "timings.json", times)
        r = res["return"]
        stats = f"mean {r['mean']:.2f} std {r['std']:.2f} min {r['min']:.2f}"
        print(f"{args.task} {args.controller}: return {stats}")
        print(f"wrote {out / 'evaluation.json'}")
        return 0

    if args.command == "compare":
        from vaisdc_mj.configtools import load_toml
        from vaisdc_mj.experiment import config_from_mapping, parse_controllers, run_compare

        data = load_toml(args.config) if args.config else {}
        ctrls = parse_controllers(args.controllers) if args.controllers else None
        scenario = args.scenario
        if scenario is None and "scenario" not in data:
            scenario = "linear"
        cfg = config_from_mapping(
            data,
            scenario=scenario,
            controllers=ctrls,
            seed=args.seed,
            plant=args.plant,
            plant_overrides={"segments": args.segments, "tissue": args.tissue},
        )
        out = _prepare_out(args.out)
        metrics, _ = run_compare(cfg, out, figures=not args.no_figures, progress=_say)
        for name, m in metrics["controllers"].items():
            st = m["settling_time"]
            print(
                f"{name:16s} settling={'never' if st is None else f'{st:.2f}s':>8s} "
                f"IAE={m['iae']:.4f} energy={m['energy']:.1f} stable={m['stable']} "
                f"qp_failures={m['qp_failures']} ({m['termination']})"
            )
        print(f"wrote {out / 'metrics.json'}")
        return 0

    if args.command == "claims":
        from vaisdc_mj.claims import audit, claims_markdown

        out = _prepare_out(args.out)
        rows = audit(out, seed=args.seed, progress=_say, vae=args.vae, data=args.data)
        print(claims_markdown(rows), end="")
        print(f"wrote {out / 'claims.json'} and {out / 'claims.md'}")
        return 0

    if args.command == "report":
        from vaisdc_mj.report import make_report

        out = _prepare_out(args.out)
        path = make_report(out, seed=args.seed, progress=_say)
        print(f"wrote {path}")
        return 0

    if args.command == "bench":
        from vaisdc_mj.bench import bench_mpc, bench_render, bench_sim
        from vaisdc_mj.provenance import write_json

        out = args.out or Path("results/bench") / f"{args.what}.json"
        _prepare_out(out.parent)
        if args.what == "vae":
            from controllers.vae_mpc import DEFAULT_CHECKPOINT
            from vaisdc_mj.bench import bench_vae

            rec = bench_vae(str(args.vae or DEFAULT_CHECKPOINT), progress=_say)
        else:
            from vaisdc_mj.bench import bench_sweep

            run = {
                "mpc": bench_mpc,
                "sim": bench_sim,
                "render": bench_render,
                "sweep": bench_sweep,
            }[args.what]
            rec = run(repeats=args.repeats, progress=_say)
        write_json(out, rec)
        keys = [k for k in ("results", "ratios", "met") if k in rec]
        print(json.dumps({k: rec[k] for k in keys}, indent=2))
        print(f"wrote {out}")
        return 0

    if args.command == "tune-pid":
        from vaisdc_mj.provenance import write_json
        from vaisdc_mj.tuning import tune_pid

        def prog(i: int, v: float) -> None:
            if i % 25 == 0:
                _say(f"evaluation {i}: objective {v:.2f}")

        rec = tune_pid(max_evals=args.max_evals, progress=prog)
        if args.out:
            _prepare_out(args.out.parent)
            write_json(args.out, rec)
            print(f"wrote {args.out}")
        print(json.dumps({"objective": rec["objective"], "gains": rec["gains"]}, indent=2))
        return 0
    raise AssertionError(args.command)  # pragma: no cover


def _render(args: argparse.Namespace) -> int:
    import time

    from controllers import make_controller
    from vaisdc_mj.experiment import parse_controllers
    from vaisdc_mj.gl import require_backend
    from vaisdc_mj.plants.mujoco_model import ChainSettings
    from vaisdc_mj.render import (
        RenderSettings,
        check_size,
        check_writable,
        record,
        render_frames,
        write_preview,
        write_video,
    )
    from vaisdc_mj.scenarios import get_scenario

    if args.plant != "mujoco":
        raise ConfigError(
            f"--plant {args.plant!r} cannot be rendered: a video needs --plant mujoco"
        )
    settings = RenderSettings(
        width=args.width,
        height=args.height,
        fps=args.fps,
        camera=args.camera,
        duration=args.duration,
    )
    names = parse_controllers(args.controllers)
    scenario = get_scenario(args.scenario, seed=args.seed)
    chain = ChainSettings(segments=args.segments, tissue=args.tissue or "contact")
    if args.out.suffix.lower() != ".mp4":
        raise ConfigError(f"--out {str(args.out)!r} must end in .mp4")
    check_writable(args.out)
    if args.preview:
        check_writable(args.preview)
    backend, auto = require_backend()
    _say(f"GL backend: {backend} ({'auto-selected' if auto else 'from MUJOCO_GL'})")
    from vaisdc_mj.plants.mujoco_plant import MujocoPlant

    t0 = time.perf_counter()
    plant = MujocoPlant(chain)
    check_size(plant.model, settings)
    recs = []
    for name in names:
        _say(f"simulating {name}")
        recs.append(
            record(plant, make_controller(name, plant.design_params, scenario.dt), scenario)
        )
    title = f"{scenario.name}, N = {plant.layout.segments}, {chain.tissue}"
    try:
        frames = render_frames(
            plant.model, recs, settings, title=title, progress=lambda j, n: _say(f"frame {j}/{n}")
        )
    except Exception as e:
        if isinstance(e, ConfigError):
            raise
        raise ConfigError(f"rendering with {backend} failed: {' '.join(str(e).split())}") from None
    path = write_video(frames, args.out, settings.fps)
    if args.preview:
        write_preview(frames, args.preview)
    h, w = frames[0].shape[:2]
    wall = time.perf_counter() - t0
    clip = (
        f"{len(frames)} frames, {w}x{h}, {settings.fps:g} fps, {len(frames) / settings.fps:.2f} s"
    )
    print(f"wrote {path}: {clip}, backend {backend}, {wall:.1f} s wall")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; return the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return _run(args)
    except ConfigError as e:
        print(f"vaisdc-mj: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vaisdc-mj: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
