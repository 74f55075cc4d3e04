"""The ``vaisdc-mj`` command line.

Every user error (a bad name, value or file) ends with one line on stderr and
exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import sqlite3
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from vaisdc_mj.model.threads import limit_blas_threads

limit_blas_threads()  # before numpy loads (the next import): one BLAS thread per process

from vaisdc_mj.model.errors import ConfigError  # noqa: E402

__all__ = ["main", "build_parser", "refuse_bad_names", "COMMANDS"]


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


#: The largest count any option takes (episodes, seeds, iterations, workers, ...): past
#: it a typo, not a study, and the refusal comes before any work.
MAX_COUNT = 10**6
#: The most forces of a fine grid (each one a linearisation and its closed loops).
MAX_GRID = 5000


def _int_at_least(lo: int, hi: int = MAX_COUNT):
    """An argparse type: an integer from ``lo`` to ``hi`` (one-line error otherwise)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = lo - 1
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(
                f"invalid value {text!r}; expected an integer from {lo} to {hi}"
            )
        return v

    return parse


_positive_int = _int_at_least(1)
_nonnegative_int = _int_at_least(0)


def _grid_size(text: str) -> int:
    """An argparse type: a fine grid's force count, 0 (none) or 2 to `MAX_GRID`."""
    v = _int_at_least(0, MAX_GRID)(text)
    if v == 1:
        raise argparse.ArgumentTypeError(
            f"invalid value {text!r}; a grid needs at least 2 forces (0: none)"
        )
    return v


def _path(text: str) -> Path:
    """An argparse type: a path, not empty (``Path("")`` would be the working directory)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"invalid path {text!r}; expected a file or folder name")
    return Path(text)


class _DefaultsFormatter(argparse.HelpFormatter):
    """Each option's help ends with its default, unless the help already says it."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (action.option_strings and "default" not in text.lower()
                and default not in (None, False, argparse.SUPPRESS)):  # fmt: skip
            text += " (default: %(default)s)"
        return text


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit status 2): the bad value and what is allowed."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _DefaultsFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} -h)\n")


def _chain_options(p: argparse.ArgumentParser) -> None:
    """The MuJoCo chain's options, the same on every command (parsed by `_chain_table`)."""
    from vaisdc_mj.model.vocabulary import BASES, TISSUE_MODES

    p.add_argument("--segments", type=_positive_int, default=None, help="chain segments N")
    p.add_argument("--tissue", default=None, help=f"{' or '.join(TISSUE_MODES)} (default first)")
    p.add_argument("--base", default=None, help=f"base hinge: {' or '.join(BASES)} (default first)")
    p.add_argument(
        "--model", type=_path, default=None,
        help="your own tool MJCF (a copy of models/soft_tool/soft_tool.xml with your values; "
        "its scene.xml beside it, else the package's). Default: the package's tool",
    )  # fmt: skip
    _physical_options(p)


#: The chain's physical values settable on every command that builds it: flag -> unit.
PHYSICAL = {
    "bending_stiffness": "EI, N m^2",
    "damping_ratio": "hinge damping ratio",
    "tool_mass": "kg",
    "tissue_stiffness": "N/m",
    "tissue_damping": "N s/m",
    "tissue_friction": "Coulomb mu",
}


def _number(text: str) -> float:
    """An argparse type: a finite number (its range is the plant's to check)."""
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"invalid value {text!r}; expected a finite number")
    return v


def _physical_options(p: argparse.ArgumentParser) -> None:
    """The chain's physical values (None: the MJCF's), and a config file's ``[plant]``."""
    for key, unit in PHYSICAL.items():
        p.add_argument(f"--{key.replace('_', '-')}", type=_number, default=None,
                       help=f"{key} ({unit}); default: the MJCF's")  # fmt: skip


def _plant_table(args: argparse.Namespace) -> dict[str, Any]:
    """A ``--config`` file's ``[plant]`` table (any ChainSettings field), or {}."""
    path = getattr(args, "plant_config", None)
    if path is None:
        return {}
    from vaisdc_mj.model.configtools import load_toml

    data = load_toml(path)
    extra = sorted(set(data) - {"plant"})
    if extra:
        raise ConfigError(
            f"config file {str(path)!r} has [{extra[0]}]; `{args.command}` reads its [plant] "
            "table only"
        )
    table = data.get("plant", {})
    if not isinstance(table, dict):
        raise ConfigError(f"config file {str(path)!r}: plant must be a table")
    return {k: v for k, v in table.items() if k != "kind"}


def _chain_table(args: argparse.Namespace) -> dict[str, Any]:
    """The chain options given, for `plant_options` or a suite task's keyword arguments."""
    keys = ("segments", "tissue", "base", *PHYSICAL)
    table = {k: v for k in keys if (v := getattr(args, k, None)) is not None}
    if getattr(args, "model", None) is not None:
        table["model"] = str(args.model)
    return table


def _choice_list(flag: str, text: str, allowed: Sequence[str]) -> tuple[str, ...]:
    """A comma-separated list of choices, each checked (one line naming a bad one)."""
    from vaisdc_mj.model.configtools import split_list
    from vaisdc_mj.model.errors import check_choice

    items = split_list(flag, text)
    if not items:
        raise ConfigError(f"{flag} {text!r} names none of: {', '.join(allowed)}")
    for t in items:
        check_choice(flag, t, allowed)
    return items


def _design_arg(args: argparse.Namespace) -> Any:
    """The ``--design-model`` file's model, read once here at the edge (None: not given)."""
    if getattr(args, "design_model", None) is None:
        return None
    from vaisdc_mj.model.design import load_design_model

    return load_design_model(args.design_model)


def _pool_options(p: argparse.ArgumentParser, no_batch: str) -> None:
    """``--workers``, ``--scheduler`` and ``--no-batch`` (its help: ``no_batch``)."""
    p.add_argument(
        "--workers", type=_positive_int, default=None, help="local processes (default: cores)"
    )
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (HOST:PORT)")
    p.add_argument("--no-batch", action="store_true", help=no_batch)


def _env_option(p: argparse.ArgumentParser) -> None:
    """``--allow-env-change``: resume results made under another environment."""
    p.add_argument(
        "--allow-env-change",
        action="store_true",
        help="resume results made under other versions (MuJoCo, solvers, Python), mixing them",
    )


def _check_env(db: Path, args: argparse.Namespace) -> None:
    """Refuse, before any write, to add to ``db`` if another environment made its results."""
    from vaisdc_mj.model.provenance import check_environment
    from vaisdc_mj.studies.sweep import db_environments

    check_environment(f"database {str(db)!r}", db_environments(db), allow=args.allow_env_change)


def refuse_bad_names(args: argparse.Namespace) -> None:
    """Refuse an unknown controller or task domain before any study is imported.

    The registries' names are known without loading their entries (plug-ins included),
    so this refusal imports neither numba nor MuJoCo nor torch.
    """
    from vaisdc_mj.controllers import CONTROLLERS
    from vaisdc_mj.model.configtools import split_list
    from vaisdc_mj.model.errors import check_choice

    extra = ("random",) if args.command == "evaluate" else ()
    for flag in ("controller", "controllers"):
        text = getattr(args, flag, None)
        if args.command == "check-controller":
            check_choice("controller", text, CONTROLLERS)
            break
        if isinstance(text, str) and text.strip():
            for name in split_list(f"--{flag}", text):
                check_choice("controller", name, (*extra, *CONTROLLERS))
    task = getattr(args, "task", None)
    if isinstance(task, str) and task.count("/") == 1 and all(task.split("/")):
        from vaisdc_mj.sim.suite import DOMAINS

        domain = task.split("/")[0]
        if domain not in DOMAINS:
            raise ConfigError(f"unknown domain {domain!r}; expected one of: {', '.join(DOMAINS)}")


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``vaisdc-mj``."""
    p = _Parser(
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
    _chain_options(c)
    c.add_argument("--out", required=True, type=_path, help="output directory")
    c.add_argument("--seed", type=_seed, default=None, help="seed of the random draws")
    c.add_argument("--config", type=_path, default=None, help="TOML config file")
    c.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    c.add_argument("--duration", type=_number, default=None,
                   help="the scenario's length (s); default: the scenario's (10 s for the presets)")  # fmt: skip
    c.add_argument(
        "--design-model", type=_path, default=None, help="design-model file (vaisdc-mj identify)"
    )
    c.add_argument(
        "--sensors", default=None,
        help="what the estimating controllers (lqg, lqg-encoder, mpc-kf) read: encoder, chord, "
        "base-moment, curvature-1, curvature-2, curvature-3 (these need a design model "
        "identified from the plant), touch (the force, always read)",
    )  # fmt: skip

    a = sub.add_parser("claims", help="audit the paper's headline claims on the paper model")
    a.add_argument("--out", required=True, type=_path, help="output folder")
    a.add_argument(
        "--seed",
        type=_seed,
        default=None,
        help="seed of the random draws (default: the scenario's own)",
    )
    a.add_argument("--vae", type=_path, default=None, help="VAE checkpoint: adds the VAE-MPC rows")
    a.add_argument(
        "--data", type=_path, default=None, help="its dataset (for the Table 2 counterpart)"
    )
    a.add_argument(
        "--mlp", type=_path, default=None, help="an MLP checkpoint: the amortized reference"
    )

    r = sub.add_parser("report", help="the main job: comparison, figures and claims report")
    r.add_argument("--out", type=_path, default=Path("results/report"), help="output folder")
    r.add_argument(
        "--seed",
        type=_seed,
        default=None,
        help="seed of the random draws (default: the scenario's own)",
    )

    b = sub.add_parser("bench", help="benchmarks, written as JSON")
    b.add_argument(
        "what",
        choices=["mpc", "sim", "render", "vae", "sweep", "eval", "flex", "cli"],
        help="which benchmark",
    )
    b.add_argument("--episodes", type=_positive_int, default=1000, help="bench eval: episodes")
    b.add_argument("--vae", type=_path, default=None, help="checkpoint for `bench vae`")
    b.add_argument(
        "--out", type=_path, default=None, help="JSON file (default results/bench/WHAT.json)"
    )
    b.add_argument(
        "--repeats", type=_positive_int, default=3,
        help="timing repeats (bench eval: back-to-back rounds, the median ratio reported)",
    )  # fmt: skip

    t = sub.add_parser("tune-pid", help="rerun the fair PID tuning (about a minute)")
    t.add_argument("--out", type=_path, default=None, help="JSON record (default: print only)")
    t.add_argument(
        "--max-evals", type=_positive_int, default=600, help="objective evaluations of the search"
    )

    e = sub.add_parser("evaluate", help="evaluate a controller as a policy on a suite task")
    e.add_argument("--task", required=True, help="DOMAIN/TASK, e.g. soft_tool/runout_force")
    e.add_argument("--controller", default=None, help="a controller name or 'random'")
    e.add_argument(
        "--controllers", default=None, help="several, comma-separated, on the same episode seeds"
    )
    e.add_argument(
        "--episodes",
        type=_positive_int,
        default=100,
        help="episodes per controller, the same seeds for each",
    )
    e.add_argument("--seed", type=_seed, default=0, help="seed of the episodes' draws")
    _chain_options(e)
    e.add_argument("--time-limit", type=float, default=None, help="episode length (s)")
    e.add_argument("--randomize", default=None,
                   help="domain randomisation: name=kind:lo:hi,... (kinds uniform, loguniform; "
                   "names bending_stiffness, damping_ratio, tissue_stiffness, tissue_damping, "
                   "tissue_friction, force_scale), drawn per episode")  # fmt: skip
    e.add_argument("--design-model", type=_path, default=None, help="design-model file (identify)")
    _pool_options(e, "one episode at a time through the dm_control environment (same results)")
    e.add_argument("--out", required=True, type=_path, help="output folder")

    v = sub.add_parser("render", help="side-by-side mp4 of controllers on the MuJoCo plant")
    v.add_argument("--scenario", default="runout", help="scenario preset (vaisdc-mj list)")
    v.add_argument(
        "--controllers", default="pid,mpc", help="controllers, comma-separated: one panel each"
    )
    v.add_argument("--plant", default="mujoco", help="mujoco (videos need the MuJoCo plant)")
    _chain_options(v)
    v.add_argument("--config", dest="plant_config", type=_path, default=None,
                    help="a TOML file whose [plant] table sets any chain field (flags override)")  # fmt: skip
    v.add_argument("--width", type=int, default=480, help="panel width (px)")
    v.add_argument("--height", type=int, default=360, help="panel height (px)")
    v.add_argument("--fps", type=float, default=30.0, help="frames per second")
    v.add_argument("--duration", type=float, default=None, help="seconds to show (default: all)")
    v.add_argument("--camera", default="side", help="camera: side, overview or oblique")
    v.add_argument(
        "--seed",
        type=_seed,
        default=None,
        help="seed of the random draws (default: the scenario's own)",
    )
    v.add_argument("--preview", type=_path, default=None, help="also write a PNG strip here")
    v.add_argument(
        "--out",
        type=_path,
        default=Path("renders/disturbance.mp4"),
        help="the mp4 file (a FILE.json sidecar beside it)",
    )
    v.add_argument(
        "--design-model", type=_path, default=None, help="design-model file for every panel"
    )

    k = sub.add_parser(
        "check-video",
        help="check an mp4: frames, duration, size, not constant (expected values from the "
        "sidecar FILE.json that render writes, unless given)",
    )
    k.add_argument("path", type=_path, help="the mp4 file")
    k.add_argument("--frames", type=_positive_int, default=None, help="expected frames")
    k.add_argument("--width", type=_positive_int, default=None, help="expected width (px)")
    k.add_argument("--height", type=_positive_int, default=None, help="expected height (px)")
    k.add_argument("--fps", type=float, default=None, help="expected frame rate")

    from vaisdc_mj.studies.vae.defaults import REPORT_DATASET as DS
    from vaisdc_mj.studies.vae.defaults import REPORT_VAE as VAE

    ds = sub.add_parser(
        "make-dataset", help="MPC closed-loop data for the VAE (defaults: the main job's)"
    )
    ds.add_argument("--out", required=True, type=_path, help="dataset folder")
    ds.add_argument("--episodes", type=_int_at_least(2), default=DS["episodes"],
                    help=f"episodes (default {DS['episodes']}, the main job's)")  # fmt: skip
    ds.add_argument("--seed", type=_seed, default=DS["seed"], help=f"seed (default {DS['seed']})")
    ds.add_argument("--duration", type=_number, default=DS["duration"],
                    help=f"episode length, s (default {DS['duration']:g})")  # fmt: skip
    ds.add_argument("--plant", default="paper", help="a registered plant (default paper)")
    ds.add_argument("--segments", type=_positive_int, default=None, help="chain segments N")

    tv = sub.add_parser(
        "train-vae", help="train the conditional VAE on a dataset (defaults: the main job's)"
    )
    tv.add_argument("--data", required=True, type=_path, help="a make-dataset folder")
    tv.add_argument("--out", required=True, type=_path, help="checkpoint file")
    tv.add_argument("--epochs", type=_positive_int, default=VAE["epochs"],
                    help=f"at most this many epochs (default {VAE['epochs']})")  # fmt: skip
    tv.add_argument("--batch", type=_positive_int, default=VAE["batch"],
                    help=f"batch size (default {VAE['batch']}; the paper's 64)")  # fmt: skip
    tv.add_argument("--lr", type=_number, default=VAE["lr"],
                    help=f"Adam learning rate (default {VAE['lr']:g}; the paper's 1e-3)")  # fmt: skip
    tv.add_argument("--patience", type=_int_at_least(0), default=VAE["patience"],
                    help=f"early stopping after this many epochs without a better validation "
                    f"loss, the best epoch kept (default {VAE['patience']}; 0: none, the paper's)")  # fmt: skip
    tv.add_argument("--seed", type=_seed, default=0, help="seed (default 0)")
    tv.add_argument("--beta", type=_number, default=VAE["beta"],
                    help=f"KL weight (default {VAE['beta']:g}; the paper's 1e-3)")  # fmt: skip
    tv.add_argument("--model", default="cvae", help="cvae (the paper's) or mlp (its decoder alone)")

    sw = sub.add_parser("sweep", help="run a sweep file; results into SQLite (resumable)")
    sw.add_argument("config", type=_path, help="sweep file (TOML: [sweep], [base], [grid])")
    sw.add_argument(
        "--db", required=True, type=_path, help="SQLite database (resumed if it exists)"
    )
    _pool_options(
        sw, "every run alone (default: runs sharing a MuJoCo chain batched, same results)"
    )
    _env_option(sw)

    sr = sub.add_parser("sweep-report", help="export a sweep database: CSV, Parquet, figures")
    sr.add_argument("--db", required=True, type=_path, help="a sweep's SQLite database")
    sr.add_argument("--out", required=True, type=_path, help="output folder")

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
    _env_option(gp)
    gp.add_argument("--base", default=None, help="base hinges, comma-separated: clamped, free")
    gp.add_argument("--model", type=_path, default=None,
                    help="your own tool MJCF for every variant (default: the package's)")  # fmt: skip
    gp.add_argument(
        "--design-model", type=_path, default=None, help="design every controller on this file"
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
        "--order", default="4",
        help="with --close: the redesign's model order (identify --order: 4, 2, 5, 8, 11, 14, "
        "17 or auto; other than 4 for lqr only)",
    )  # fmt: skip
    gp.add_argument(
        "--seed",
        type=_seed,
        default=None,
        help="seed of the random draws (default: the scenario's own)",
    )
    gp.add_argument("--duration", type=_number, default=None,
                    help="every run's length (s); default: the scenario preset's")  # fmt: skip
    gp.add_argument(
        "--workers", type=_positive_int, default=None, help="local processes (default: cores)"
    )
    gp.add_argument("--out", required=True, type=_path, help="output folder")

    se = sub.add_parser(
        "sensing", help="estimation gap and sensor selection: LQR on full state against LQG"
    )
    _chain_options(se)
    se.add_argument("--config", dest="plant_config", type=_path, default=None,
                    help="a TOML file whose [plant] table sets any chain field (flags override)")  # fmt: skip
    se.add_argument("--scenario", default="runout", help="scenario preset")
    se.add_argument("--seeds", type=_int_at_least(2), default=8, help="seeded scenarios")
    se.add_argument("--design-model", type=_path, default=None,
                    help="also the redesigned controllers, on this file's model")  # fmt: skip
    se.add_argument("--oracle", type=_path, default=None,
                    help="also the oracle: LQR and LQG on this full-state model "
                    "(linearize --save-model; the chain's own full linearisation)")  # fmt: skip
    se.add_argument("--duration", type=_number, default=None,
                    help="every run's length (s); default: the scenario preset's")  # fmt: skip
    se.add_argument(
        "--workers", type=_positive_int, default=None, help="local processes (default: cores)"
    )
    _env_option(se)
    se.add_argument("--out", required=True, type=_path, help="output folder")

    ev = sub.add_parser(
        "envelope", help="stability envelopes: force slope, runout jump, noise, delay"
    )
    ev.add_argument("--controllers", default="pid,lqr,mpc", help="controllers, comma-separated")
    ev.add_argument("--plant", default="paper", help="paper or mujoco")
    _chain_options(ev)
    ev.add_argument("--config", dest="plant_config", type=_path, default=None,
                    help="a TOML file whose [plant] table sets any chain field (flags override)")  # fmt: skip
    ev.add_argument("--iterations", type=_int_at_least(1, 60), default=8, help="bisection steps")
    ev.add_argument("--duration", type=_number, default=None,
                    help="every search's run length (s); default: 10 s (the jump search 6 s, "
                    "the runout search the preset's)")  # fmt: skip
    ev.add_argument(
        "--seeds",
        type=_int_at_least(0, 1000),
        default=0,
        help="randomised searches per controller (0: one, fixed)",
    )
    ev.add_argument("--design-model", type=_path, default=None, help="design-model file (identify)")
    ev.add_argument(
        "--no-batch", action="store_true", help="MuJoCo runs one at a time (same envelopes)"
    )
    ev.add_argument("--out", required=True, type=_path, help="output folder")

    for name, helptext in (
        ("linearize", "linearise the MuJoCo plant: poles, gains, zeros, closed loops"),
        (
            "identify",
            "identify a design model of the plant (4 states, or any order) from excited data",
        ),
    ):
        li = sub.add_parser(name, help=helptext)
        li.add_argument("--plant", default="mujoco", help="mujoco (identify also: paper)")
        _chain_options(li)
        li.add_argument("--config", dest="plant_config", type=_path, default=None,
                        help="a TOML file whose [plant] table sets any chain field (flags override)")  # fmt: skip
        li.add_argument("--forces", default=None, help="force levels (N), comma-separated")
        li.add_argument("--seed", type=_seed, default=0, help="seed of the excitation draws")
        li.add_argument("--out", required=True, type=_path, help="output folder")
        li.add_argument(
            "--grid", type=_grid_size, default=200,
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

    sub.add_parser(
        "list", help="list the registries: controllers, plants, design models, scenarios, tasks"
    )
    cc = sub.add_parser(
        "check-controller",
        help="run the controller contract's checks on a registered controller (a plug-in's)",
    )
    cc.add_argument("controller", help="a name from `vaisdc-mj list`")
    cc.add_argument(
        "--duration", type=float, default=1.0, help="closed-loop runs' length, s (default 1)"
    )
    return p


def _say(msg: str) -> None:
    if sys.stderr.isatty():  # above any progress bar, which tqdm redraws below
        from tqdm import tqdm

        tqdm.write(f"[vaisdc-mj] {msg}", file=sys.stderr)
        return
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


def _bar(total: int, unit: str):
    """A progress callback: a tqdm bar (rate, time left) on a terminal, plain lines otherwise.

    Off a terminal (CI logs) it prints the first and last step and about every tenth
    in between, each with the rate and the time left.
    """
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=total, unit=unit, file=sys.stderr, dynamic_ncols=True)

        def step(msg: str) -> None:
            bar.set_postfix_str(msg[-60:], refresh=False)
            bar.update(1)
            if bar.n >= total:
                bar.close()

        return step
    import time

    start, k = 0.0, 0
    every = max(1, total // 10)

    def line(msg: str) -> None:
        nonlocal start, k
        k += 1
        if k == 1:
            start = time.perf_counter()  # rates count from the first step
        if k in (1, total) or k % every == 0:
            el = time.perf_counter() - start
            tail = f": {msg}" if msg else ""
            if k == 1:  # no rate from one step
                _say(f"{k}/{total} {unit}{tail}")
                return
            rate = (k - 1) / el if el > 0 else math.inf
            left = (total - k) / rate if rate > 0 else math.inf
            _say(f"{k}/{total} {unit} ({rate:.3g}/s, {left:.0f} s left){tail}")

    return line


def _stages(total: int):
    """Stage lines with the time so far; no time left (the stages differ tenfold in length)."""
    import time

    start, k = time.perf_counter(), 0

    def line(name: str) -> None:
        nonlocal k
        k += 1
        _say(f"stage {k}/{total} at {time.perf_counter() - start:.0f} s: {name}")

    return line


def _count(unit: str):
    """A ``(k, n)`` callback (k of n done) that drives a `_bar` of ``n`` ``unit``."""
    state: dict[str, Any] = {"bar": None, "k": 0}

    def step(k: int, n: int) -> None:
        if state["bar"] is None:
            state["bar"] = _bar(n, unit)
        while state["k"] < k:
            state["k"] += 1
            state["bar"]("")

    return step


def _runs_progress():
    """A ``(k, n, status)`` callback for sweeps and gap studies: a bar per total ``n``."""
    bars: dict[int, Any] = {}

    def step(k: int, n: int, status: str) -> None:
        if n not in bars:
            bars[n] = _bar(n, "runs")
        bars[n](status)
        if k >= n:  # finished: a later sweep of the same size gets a bar of its own
            del bars[n]

    return step


def write_text(path: Path, text: str) -> Path:
    """`vaisdc_mj.model.provenance.write_text`, imported when first used (a light parser)."""
    from vaisdc_mj.model.provenance import write_text as atomic

    return atomic(path, text)


def _provenance(
    path: Path,
    args: argparse.Namespace,
    config: dict,
    seed: int | None,
    extra: dict | None = None,
    chain: Any = None,
) -> None:
    """Write the provenance; with ``chain`` (a plant's settings) what its MJCF compiles to."""
    from vaisdc_mj.model.provenance import write_provenance

    extra = dict(extra or {})
    from vaisdc_mj.sim.plants import ChainSettings

    if isinstance(chain, ChainSettings):  # the compiled MJCF's hash and physical values
        from vaisdc_mj.sim.plants.mujoco_model import chain_record

        extra["chain"] = chain_record(chain)
    write_provenance(path, args.command, config, seed, extra)


def _cmd_list(args: argparse.Namespace) -> int:
    from vaisdc_mj.controllers import CONTROLLERS
    from vaisdc_mj.model.design import DESIGN_MODELS
    from vaisdc_mj.sim.plants import PLANTS
    from vaisdc_mj.sim.scenarios import SCENARIOS
    from vaisdc_mj.sim.suite import ALL_TASKS

    print("controllers:")
    for n, v in CONTROLLERS.items():
        print(f"  {n:18s} {v.description}")
    print("plants:")
    for n, e in PLANTS.items():
        print(f"  {n:18s} {e.description}")
    print("design models: " + ", ".join(DESIGN_MODELS))
    print("scenarios: " + ", ".join(SCENARIOS))
    print("suite tasks: " + ", ".join(f"{d}/{t}" for d, t in ALL_TASKS))
    return 0


def _cmd_check_controller(args: argparse.Namespace) -> int:
    from vaisdc_mj.model.errors import check_positive
    from vaisdc_mj.sim.conformance import check_controller

    check_positive("--duration", args.duration)
    report = check_controller(args.controller, duration=args.duration)
    print(report.text())
    return 0 if report.passed else 1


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


def _cmd_sweep(args: argparse.Namespace) -> int:
    import os

    from vaisdc_mj.studies.sweep import expand, load_sweep, run_sweep

    spec = load_sweep(args.config)
    runs = expand(spec)
    _check_env(args.db, args)
    if args.scheduler is not None:  # an unreachable scheduler is refused before any write
        from vaisdc_mj.studies.fanout import check_scheduler

        check_scheduler(args.scheduler)
    _prepare_out(args.db.parent if str(args.db.parent) else Path("."))
    workers = args.workers or os.cpu_count() or 1
    where = f"Dask scheduler {args.scheduler}" if args.scheduler else f"{workers} local workers"
    _say(f"{len(runs)} runs on {where}")
    _provenance(args.db.with_name(args.db.name + ".json"), args, spec, spec.get("seed"))
    counts = run_sweep(runs, args.db, name=spec["name"], workers=workers, scheduler=args.scheduler,
                       progress=_runs_progress(), batch=not args.no_batch,
                       allow_env_change=args.allow_env_change)  # fmt: skip
    print(
        f"{args.db}: {counts['done']} done, {counts['failed']} failed, {counts['skipped']} already there"
    )
    return 0


def _cmd_sweep_report(args: argparse.Namespace) -> int:
    from vaisdc_mj.studies.sweep import db_environments, read_results
    from vaisdc_mj.studies.sweepreport import export

    # A file that is not a sweep database fails here, before any output.
    rows = read_results(args.db)
    out = _prepare_out(args.out)
    paths = export(args.db, out)
    for fp, vers in db_environments(args.db).items():
        n = sum(r["env"] == fp for r in rows)
        what = ", ".join(f"{k} {v}" for k, v in sorted(vers.items())) or "versions not recorded"
        print(f"environment {fp}: {n} runs ({what})")
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def _cmd_gap(args: argparse.Namespace) -> int:
    import os

    from vaisdc_mj.sim.scenarios import get_scenario
    from vaisdc_mj.studies.experiment import parse_controllers
    from vaisdc_mj.studies.gap import gap_runs, gap_study, parse_values

    get_scenario(args.scenario)
    from vaisdc_mj.model.vocabulary import BASES, TISSUE_MODES
    from vaisdc_mj.sim.plants import require_capability

    require_capability(args.plant, "chain", "gap")
    tissues = _choice_list("--tissue", args.tissue, (*TISSUE_MODES, "contact"))
    stiffness = parse_values(args.stiffness, float, "stiffness")
    bases = ("clamped",) if args.base is None else _choice_list("--base", args.base, BASES)
    if args.stiffness is not None and "free" in bases:
        raise ConfigError("--stiffness springs a clamped base; give it without --base free")
    if args.design_model is not None and args.close:
        raise ConfigError("--design-model and --close both set the design model; give one")
    if args.transfer and not args.close:
        raise ConfigError("--transfer tests the closure's redesigns on every plant; add --close")
    if args.order != "4":
        from vaisdc_mj.studies.identify import IdentifySettings, check_order

        if not args.close:
            raise ConfigError(
                f"--order {args.order!r} sets the closure's design model; add --close"
            )
        check_order(args.order, IdentifySettings())
        others = [c for c in parse_controllers(args.controllers) if c != "lqr"]
        if others:
            raise ConfigError(
                f"--order {args.order!r}: only lqr designs on a model of another order than 4; "
                f"drop {', '.join(others)} from --controllers"
            )
    runs = gap_runs(
        args.scenario, parse_controllers(args.controllers), parse_values(args.segments, int, "segments"),
        design_file=None if args.design_model is None else str(args.design_model),
        plant=args.plant, bases=bases, base_stiffness=stiffness,
        tissue_stiffness=parse_values(args.tissue_stiffness, float, "tissue-stiffness"),
        friction=parse_values(args.friction, float, "friction"), tissues=tissues, seed=args.seed,
        model=None if args.model is None else str(args.model), duration=args.duration,
    )  # fmt: skip
    if args.transfer:
        from vaisdc_mj.studies.gap import variant_label
        from vaisdc_mj.studies.transfer import check_transfer

        check_transfer(runs, variant_label)
    _check_env(args.out / "gap.sqlite", args)
    out = _prepare_out(args.out)
    _provenance(out / "provenance.json", args,
                {"runs": runs, "close": args.close, "transfer": args.transfer}, args.seed)  # fmt: skip
    workers = args.workers or os.cpu_count() or 1
    title = f"{args.scenario}, {', '.join(tissues)}"
    if args.close:
        from vaisdc_mj.studies.gap import close_study

        path, _ = close_study(
            runs, out, title, workers=workers, progress=_say, step=_runs_progress(),
            allow_env_change=args.allow_env_change, transfer=args.transfer, order=args.order,
        )  # fmt: skip
    else:
        path = gap_study(runs, out, title, workers=workers, progress=_runs_progress(),
                         allow_env_change=args.allow_env_change)  # fmt: skip
    print(path.read_text(), end="")
    print(f"wrote {path}")
    return 0


def _cmd_linearize(args: argparse.Namespace) -> int:
    from vaisdc_mj.controllers import make_controller
    from vaisdc_mj.model.design import PaperDesignModel
    from vaisdc_mj.model.provenance import write_json
    from vaisdc_mj.sim.plants import make_plant, plant_options, require_capability
    from vaisdc_mj.studies.experiment import parse_controllers
    from vaisdc_mj.studies.gap import parse_values
    from vaisdc_mj.studies.linearize import (
        analyse,
        band,
        band_markdown,
        buckling_onset,
        check_forces,
        full_state_rows,
        linearize_markdown,
        linearize_plant,
        observability_markdown,
        observability_report,
    )

    require_capability(args.plant, "mjmodel", "linearize")
    forces = check_forces(parse_values("1,2,3,4" if args.forces is None else args.forces, float,
                                       "forces"))  # fmt: skip
    names = parse_controllers(args.controllers)
    settings = plant_options(args.plant, _plant_table(args), _chain_table(args))
    plant = make_plant(args.plant, settings)
    plant.check_forces(forces)
    given = _design_arg(args)
    paper = PaperDesignModel(plant.design_params)
    ctrls = {n: make_controller(n, given or paper, 0.02) for n in names}
    out = _prepare_out(args.out)
    config = {"plant": settings, "forces": forces, "controllers": names, "grid": args.grid,
              "design_model": args.design_model, "save_model": args.save_model}  # fmt: skip
    _provenance(out / "provenance.json", args, config, None, chain=settings)
    rows, maps = [], []
    for f in forces:
        _say(f"linearising at f = {f:g} N")
        lin = linearize_plant(plant, f)
        rows.append(analyse(lin, paper, ctrls))
        maps.append((f, lin.A, full_state_rows(lin, plant)))
    onset = buckling_onset(plant, 0.05, 2.0 * max(forces))
    title = f"MuJoCo N = {plant.layout.segments}, {settings.base} base, {settings.tissue}"
    seen = observability_report(maps)
    fine = None
    if args.grid and max(forces) > min(forces):
        _say(f"the fine grid: {args.grid} forces from {min(forces):g} to {max(forces):g} N")
        fine = band(plant, min(forces), max(forces), n=args.grid, gains=ctrls)
    if args.save_model:
        from vaisdc_mj.model.design import save_design_model
        from vaisdc_mj.model.provenance import code_revision, config_hash, versions
        from vaisdc_mj.studies.linearize import force_grid, full_state_model

        plant_cfg = {"kind": args.plant, **_chain_table(args)}
        lo, hi = min(forces), max(forces)  # (one force: a model of that force alone)
        nodes = force_grid(plant, lo, hi, max(args.grid, 2))[0] if hi > lo else [lo]
        _say(f"the full-state model: {len(nodes)} forces from {min(forces):g} to {max(forces):g} N")
        meta = {"plant": plant_cfg, "plant_hash": config_hash(plant_cfg), "versions": versions(),
                "code": code_revision()}  # fmt: skip
        save_design_model(full_state_model(plant, nodes, 0.02, meta), out / "full_state_model.json")
    write_json(out / "linearize.json", {"config": config, "buckling_onset": onset, "forces": rows,
                                        "band": fine, "observability": seen})  # fmt: skip
    md = linearize_markdown(rows, title, onset)
    if fine is not None:
        md += "\n" + band_markdown(fine, title)
    md += "\n" + observability_markdown(seen, title)
    write_text(out / "linearize.md", md)
    print(md, end="")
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

    model = identify_set(members, plant_cfg, s, meta, _say)
    _say("robust LQR: one gain per force over every member")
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
    chain = _chain_table(args)
    settings = plant_options(args.plant, _plant_table(args), chain)
    plant = make_plant(args.plant, settings)  # bad settings fail before any run
    if args.plant == "mujoco":
        plant.check_forces(s.forces)
    members = _vertex_members(args, settings)
    out = _prepare_out(args.out)
    plant_cfg = {"kind": args.plant, **_plant_table(args), **chain}
    meta = {"plant": plant_cfg, "plant_hash": config_hash(plant_cfg), "seed": args.seed,
            "versions": versions(), "code": code_revision()}  # fmt: skip
    _provenance(out / "provenance.json", args, {"plant": plant_cfg, "identify": s}, args.seed,
                chain=settings)  # fmt: skip
    if members:
        model = _identify_vertices(members, plant_cfg, meta, s, out)
    elif args.order == "4":
        model = identify(lambda: make_plant(args.plant, settings), s, meta, progress=_say)
    else:
        from vaisdc_mj.model.provenance import write_json
        from vaisdc_mj.studies.identify import identify_order, order_markdown

        model, table = identify_order(lambda: make_plant(args.plant, settings), order, s, meta,
                                      progress=_say)  # fmt: skip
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


def _cmd_envelope(args: argparse.Namespace) -> int:
    from vaisdc_mj.model.provenance import write_json
    from vaisdc_mj.sim.plants import plant_options
    from vaisdc_mj.studies.envelope import envelope_markdown, plant_envelopes
    from vaisdc_mj.studies.experiment import parse_controllers

    names = parse_controllers(args.controllers)
    settings = plant_options(args.plant, _plant_table(args), _chain_table(args))
    if args.seeds < 0:
        raise ConfigError(f"--seeds {args.seeds}; expected an integer >= 0")
    design = _design_arg(args)
    if args.duration is not None:  # (a Scenario checks it: positive, whole periods)
        from vaisdc_mj.model.configtools import replace_checked
        from vaisdc_mj.sim.scenarios import Scenario

        sc = replace_checked(Scenario(), "--duration", duration=args.duration)
        from vaisdc_mj.studies.envelope import BOUNDS

        if sc.n_steps < BOUNDS["delay"][0]:
            raise ConfigError(
                f"--duration {args.duration:g}: the delay search reaches {BOUNDS['delay'][0]} "
                f"control periods ({BOUNDS['delay'][0] * sc.dt:g} s); give at least that"
            )
    from vaisdc_mj.controllers import make_controller
    from vaisdc_mj.sim.plants import make_plant
    from vaisdc_mj.sim.scenarios import get_scenario
    from vaisdc_mj.studies.experiment import dry_run

    plant = make_plant(args.plant, settings)
    sc = get_scenario("runout")
    for name in names:  # every controller served by the plant, before any write
        dry_run(plant, make_controller(name, design or plant.design_model, sc.dt), sc)
    out = _prepare_out(args.out)
    config = {"controllers": names, "plant": args.plant, "plant_settings": settings,
              "iterations": args.iterations, "design_model": args.design_model,
              "seeds": args.seeds, "duration": args.duration}  # fmt: skip
    _provenance(out / "provenance.json", args, config, None, chain=settings)
    title, res = plant_envelopes(names, args.plant, settings, args.iterations, progress=_say,
                                 design=design, seeds=args.seeds, batch=not args.no_batch,
                                 duration=args.duration)  # fmt: skip
    write_json(out / "envelope.json", {"plant": title, "envelopes": res, "config": config})
    md = envelope_markdown(res, title)
    write_text(out / "envelope.md", md)
    print(md, end="")
    return 0


def _cmd_make_dataset(args: argparse.Namespace) -> int:
    from vaisdc_mj.studies.vae.dataset import DatasetConfig, make_dataset

    cfg = DatasetConfig(episodes=args.episodes, seed=args.seed, duration=args.duration,
                        plant=args.plant, segments=args.segments)  # fmt: skip
    out = _prepare_out(args.out)
    bar = _bar(cfg.episodes, "episodes")
    path = make_dataset(cfg, out, progress=lambda k, n: bar(f"episode {k}/{n}"))
    print(f"wrote {path}")
    return 0


def _cmd_train_vae(args: argparse.Namespace) -> int:
    from vaisdc_mj.studies.vae.dataset import load_dataset
    from vaisdc_mj.studies.vae.figures import plot_loss
    from vaisdc_mj.studies.vae.model import VAEConfig, save_checkpoint, train_vae

    data = load_dataset(args.data)
    cfg = VAEConfig(epochs=args.epochs, seed=args.seed, beta=args.beta, model=args.model,
                    batch=args.batch, lr=args.lr, patience=args.patience or None)  # fmt: skip
    _prepare_out(args.out.parent)

    bar = _bar(cfg.epochs, "epochs") if sys.stderr.isatty() else None

    def prog(e: int, n: int, tr: float, va: float) -> None:
        if bar is not None:
            bar(f"loss {tr:.4f} / {va:.4f}")
        elif e == 1 or e % 10 == 0 or e == n:
            _say(f"epoch {e}/{n}: training loss {tr:.4f}, validation loss {va:.4f}")

    ckpt = train_vae(data, cfg, progress=prog)
    save_checkpoint(ckpt, args.out)
    _provenance(args.out.with_name(args.out.name + ".json"), args,
                {"vae": cfg, "dataset": str(args.data), "dataset_hash": data.content_hash}, args.seed)  # fmt: skip
    fig = plot_loss(ckpt["history"], args.out.with_suffix(".loss.png"))
    print(f"wrote {args.out} and {fig}")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    import os

    from vaisdc_mj.controllers import CONTROLLERS
    from vaisdc_mj.model.errors import check_choice, check_positive
    from vaisdc_mj.model.provenance import environment, write_json, write_table
    from vaisdc_mj.studies.evaluate import evaluate_many, performance_profile_figure, split_task

    domain, task = split_task(args.task)
    if (args.controller is None) == (args.controllers is None):
        raise ConfigError("give --controller NAME or --controllers A,B,...")
    text = args.controller if args.controllers is None else args.controllers
    from vaisdc_mj.model.configtools import split_list

    names = split_list("--controllers", text)
    if not names:
        raise ConfigError(f"--controllers {text!r} names no controller")
    for n in names:
        check_choice("controller", n, ("random", *CONTROLLERS))
    kwargs = _chain_table(args)
    physical = {k: kwargs.pop(k) for k in PHYSICAL if k in kwargs}
    if physical:  # (the task's chain argument: ChainSettings fields beyond its own)
        kwargs["chain"] = physical
    if args.time_limit is not None:
        kwargs["time_limit"] = check_positive("--time-limit", args.time_limit)
    if args.randomize is not None:
        from vaisdc_mj.sim.randomize import parse_randomization

        kwargs["randomize"] = parse_randomization(args.randomize)
    from vaisdc_mj.sim import suite

    env = suite.load(domain, task, task_kwargs={**kwargs, "random": args.seed})  # checks it all
    if args.time_limit is not None:
        from vaisdc_mj.sim.scenarios import MAX_PERIODS

        dt = env.control_timestep()
        periods = args.time_limit / dt
        if periods > MAX_PERIODS:  # (the scenario's own check, before any write)
            raise ConfigError(
                f"--time-limit {args.time_limit:g} s is {periods:.3g} control periods of "
                f"{dt:g} s; at most {MAX_PERIODS:.0e}"
            )
        n = round(periods)
        if n < 1 or abs(n * dt - args.time_limit) > 1e-9 * max(1.0, args.time_limit):
            raise ConfigError(
                f"--time-limit {args.time_limit:g} s is not a whole number of the task's "
                f"{dt:g} s control periods (at least one)"
            )
    if args.scheduler is not None:
        from vaisdc_mj.studies.fanout import check_scheduler

        check_scheduler(args.scheduler)
    design = _design_arg(args)
    from vaisdc_mj.studies.evaluate import check_controllers

    check_controllers(domain, task, names, task_kwargs=kwargs, seed=args.seed, design=design)
    out = _prepare_out(args.out)
    # Starts clean: no result of an earlier evaluation sits beside this one's provenance.
    for name in ("evaluation.json", "timings.json", "performance_profile.png", "episodes.csv",
                 "episodes.parquet"):  # fmt: skip
        (out / name).unlink(missing_ok=True)
    config = {
        "task": args.task,
        "controllers": names,
        "episodes": args.episodes,
        "task_kwargs": kwargs,
    }
    from vaisdc_mj.sim.plants import ChainSettings

    chain = ChainSettings(**{k: kwargs[k] for k in ("segments", "tissue", "base", "model")
                             if k in kwargs}, **kwargs.get("chain", {}))  # fmt: skip
    _provenance(out / "provenance.json", args, config, args.seed, chain=chain)
    bar = _bar(len(names) * args.episodes, "episodes")

    def prog(name: str, k: int, ret: float) -> None:
        bar(f"{name} episode {k}/{args.episodes}: return {ret:.2f}")

    res, times = evaluate_many(domain, task, names, episodes=args.episodes, seed=args.seed,
                               task_kwargs=kwargs, progress=prog, design=design,
                               workers=args.workers or os.cpu_count() or 1, scheduler=args.scheduler,
                               batch=not args.no_batch)  # fmt: skip
    res.update(environment())
    write_json(out / "evaluation.json", res)
    write_json(out / "timings.json", times)
    from vaisdc_mj.studies.evaluate import episode_rows

    write_table(out / "episodes", episode_rows(res))
    fig = performance_profile_figure(res, out / "performance_profile.png")
    from vaisdc_mj.sim.stats import iqm_text

    for name, r in res["controllers"].items():
        st = r["return"]
        print(f"{args.task} {name}: return IQM {iqm_text(st, '.2f')}, mean {st['mean']:.2f}, "
              f"median {st['median']:.2f}, min {st['min']:.2f}; IAE IQM {iqm_text(r['iae'])}; "
              f"{r['ended_early']} of {st['n']} episodes ended early")  # fmt: skip
    for pair, v in res["probability_of_improvement"].items():
        ci = v["ci95"]
        print(
            f"P({pair}) = {v['value']:.3f}" + ("" if ci is None else f" [{ci[0]:.3f}, {ci[1]:.3f}]")
        )
    print(f"wrote {out / 'evaluation.json'} and {fig}")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from vaisdc_mj.model.configtools import load_toml
    from vaisdc_mj.studies.experiment import (
        check_controllers,
        config_from_mapping,
        parse_controllers,
        run_compare,
    )

    data = load_toml(args.config) if args.config else {}
    ctrls = None if args.controllers is None else parse_controllers(args.controllers)
    scenario = args.scenario
    if scenario is None and "scenario" not in data:
        scenario = "linear"
    cfg = config_from_mapping(
        data, scenario=scenario, controllers=ctrls, seed=args.seed, plant=args.plant,
        plant_overrides=_chain_table(args),
        design_model_file=args.design_model,
    )  # fmt: skip
    if args.sensors is not None:
        cfg = _with_sensors(cfg, data, args, scenario)
    if args.duration is not None:
        import dataclasses

        from vaisdc_mj.model.configtools import replace_checked

        sc = replace_checked(cfg.scenario, "--duration", duration=args.duration)
        cfg = dataclasses.replace(cfg, scenario=sc)
    check_controllers(cfg)  # (before any write)
    out = _prepare_out(args.out)
    _provenance(out / "provenance.json", args, cfg.to_dict(), cfg.scenario.seed,
                chain=cfg.plant_settings)  # fmt: skip
    metrics, _ = run_compare(cfg, out, figures=not args.no_figures, progress=_say)
    for name, m in metrics["controllers"].items():
        st = m["settling_time"]
        kept = m.get("contact_kept")
        contact = (
            "n/a" if kept is None else ("kept" if kept else f"lost at {m['contact_lost_at']:.3g}s")
        )
        print(
            f"{name:16s} settling={'never' if st is None else f'{st:.2f}s':>8s} "
            f"IAE={m['iae']:.4f} energy={m['energy']:.1f} stable={m['stable']} "
            f"contact={contact} qp_failures={m['qp_failures']} ({m['termination']})"
        )
    print(f"wrote {out / 'metrics.json'}")
    return 0


def _with_sensors(
    cfg: Any, data: dict[str, Any], args: argparse.Namespace, scenario: str | None
) -> Any:
    # --sensors for every estimating controller of the run, each built once here: a bad
    # or unobservable sensor set is a one-line error before anything is written.
    from vaisdc_mj.controllers import CONTROLLERS, Estimated
    from vaisdc_mj.model.configtools import split_list
    from vaisdc_mj.studies.experiment import config_controller, config_from_mapping, make_plant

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
        {**data, "controllers": table}, scenario=scenario, controllers=tuple(cfg.controllers),
        seed=args.seed, plant=args.plant, plant_overrides=_chain_table(args),
        design_model_file=args.design_model,
    )  # fmt: skip
    plant = make_plant(cfg)
    for n in est:
        config_controller(cfg, n, plant)
    return cfg


def _cmd_sensing(args: argparse.Namespace) -> int:
    import os

    from vaisdc_mj.sim.scenarios import get_scenario
    from vaisdc_mj.studies.sensing import sensing_runs, sensing_study

    get_scenario(args.scenario)
    plant = {"kind": "mujoco", **_plant_table(args), **_chain_table(args)}
    design = None if args.design_model is None else str(args.design_model)
    oracle = None if args.oracle is None else str(args.oracle)
    if oracle is not None:
        from vaisdc_mj.model.design import load_design_model

        if (kind := load_design_model(oracle).kind) != "full-state":
            raise ConfigError(f"--oracle {oracle!r} is a {kind!r} model; expected a full-state "
                              "one (vaisdc-mj linearize --save-model)")  # fmt: skip
    seeds = tuple(range(args.seeds))
    # every run checked before any write
    sensing_runs(plant, args.scenario, seeds, design, oracle, args.duration)
    _check_env(args.out / "sensing.sqlite", args)
    out = _prepare_out(args.out)
    _provenance(out / "provenance.json", args, {"plant": plant, "scenario": args.scenario,
                                                "seeds": args.seeds, "design_model": design,
                                                "oracle": oracle, "duration": args.duration},
                None)  # fmt: skip
    path, _ = sensing_study(plant, out, scenario=args.scenario, seeds=seeds, design_file=design,
                            oracle_file=oracle,
                            workers=args.workers or os.cpu_count() or 1, step=_runs_progress(),
                            allow_env_change=args.allow_env_change,
                            duration=args.duration)  # fmt: skip
    print(path.read_text(), end="")
    print(f"wrote {path}")
    return 0


def _cmd_claims(args: argparse.Namespace) -> int:
    from vaisdc_mj.studies.claims import audit, check_audit_inputs, claims_markdown

    check_audit_inputs(args.vae, args.data, args.mlp)  # (before any write)
    out = _prepare_out(args.out)
    _provenance(out / "provenance.json", args, {"vae": args.vae, "data": args.data}, args.seed)
    rows = audit(out, seed=args.seed, progress=_say, vae=args.vae, data=args.data, mlp=args.mlp)
    print(claims_markdown(rows), end="")
    print(f"wrote {out / 'claims.json'} and {out / 'claims.md'}")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from vaisdc_mj.studies.report import make_report

    out = _prepare_out(args.out)
    _provenance(out / "provenance.json", args, {"out": args.out}, args.seed)
    from vaisdc_mj.studies.report import STAGES

    path = make_report(out, seed=args.seed, progress=_say, stage=_stages(len(STAGES)))
    print(f"wrote {path}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from vaisdc_mj.model.errors import check_can_create
    from vaisdc_mj.model.provenance import write_json

    out = args.out or Path("results/bench") / f"{args.what}.json"
    if out.suffix != ".json":
        raise ConfigError(f"--out {str(out)!r} must end in .json")
    check_can_create(out, "--out")
    if args.vae is not None and args.what != "vae":
        raise ConfigError(f"--vae applies to `bench vae`, not `bench {args.what}`")
    if args.what == "cli":  # (imports nothing heavy itself: it times the command line)
        from vaisdc_mj.bench.startup import bench_cli

        _prepare_out(out.parent)
        rec = bench_cli(repeats=args.repeats, progress=_say)
        write_json(out, rec)
        print(json.dumps({k: rec[k] for k in ("ratios", "met")}, indent=2))
        print(f"wrote {out}")
        return 0
    checkpoint = None
    if args.what == "vae":
        from vaisdc_mj.controllers.decoder import load_decoder
        from vaisdc_mj.controllers.vae_mpc import DEFAULT_CHECKPOINT

        checkpoint = str(args.vae or DEFAULT_CHECKPOINT)
        load_decoder(checkpoint)  # a missing or broken checkpoint fails before the bench
    from vaisdc_mj.bench import benchmarks as bench

    _prepare_out(out.parent)
    if checkpoint is not None:
        rec = bench.bench_vae(checkpoint, progress=_say)
    else:
        run = {"mpc": bench.bench_mpc, "sim": bench.bench_sim, "render": bench.bench_render,
               "sweep": bench.bench_sweep, "eval": bench.bench_eval,
               "flex": bench.bench_flex}[args.what]  # fmt: skip
        kw = {"episodes": args.episodes} if args.what == "eval" else {}
        rec = run(repeats=args.repeats, progress=_say, **kw)
    write_json(out, rec)
    keys = [k for k in ("results", "ratios", "met") if k in rec]
    print(json.dumps({k: rec[k] for k in keys}, indent=2))
    print(f"wrote {out}")
    return 0


def _cmd_tune_pid(args: argparse.Namespace) -> int:
    from vaisdc_mj.model.provenance import write_json
    from vaisdc_mj.studies.tuning import tune_pid

    def prog(i: int, v: float) -> None:
        if i % 25 == 0:
            _say(f"evaluation {i}: objective {v:.2f}")

    if args.out:
        from vaisdc_mj.model.errors import check_can_create

        if args.out.suffix != ".json":
            raise ConfigError(f"--out {str(args.out)!r} must end in .json")
        check_can_create(args.out, "--out")  # (before the search, minutes of it)
        _prepare_out(args.out.parent)
    rec = tune_pid(max_evals=args.max_evals, progress=prog)
    if args.out:
        write_json(args.out, rec)
        print(f"wrote {args.out}")
    print(json.dumps({"objective": rec["objective"], "gains": rec["gains"]}, indent=2))
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    import time

    from vaisdc_mj.media.render import RenderSettings, VideoJob, check_job, render_video
    from vaisdc_mj.sim.gl import require_backend
    from vaisdc_mj.sim.plants import plant_options, require_capability
    from vaisdc_mj.sim.scenarios import get_scenario
    from vaisdc_mj.studies.experiment import parse_controllers

    require_capability(args.plant, "mjmodel", "render")
    settings = RenderSettings(width=args.width, height=args.height, fps=args.fps,
                              camera=args.camera, duration=args.duration)  # fmt: skip
    names = parse_controllers(args.controllers)
    design = _design_arg(args)  # read once, before any run
    job = VideoJob(
        scenario=get_scenario(args.scenario, seed=args.seed),
        controllers=names,
        chain=plant_options(args.plant, _plant_table(args), _chain_table(args)),
        settings=settings,
        designs=() if design is None else (design,) * len(names),
    )
    checked = check_job(job, args.out, args.preview)  # every input, before any output
    backend, auto = require_backend()
    _say(f"GL backend: {backend} ({'auto-selected' if auto else 'from MUJOCO_GL'})")
    t0 = time.perf_counter()
    bar = _count("frames")
    path, frames = render_video(job, args.out, args.preview, progress=_say, frames_done=bar,
                                checked=checked)  # fmt: skip
    h, w = frames[0].shape[:2]
    video = {"frames": len(frames), "width": w, "height": h, "fps": settings.fps}
    _provenance(path.with_suffix(".json"), args, {**job.to_dict(), "backend": backend}, args.seed,
                {"video": video}, chain=job.chain)  # fmt: skip
    clip = (
        f"{len(frames)} frames, {w}x{h}, {settings.fps:g} fps, {len(frames) / settings.fps:.2f} s"
    )
    print(f"wrote {path}: {clip}, backend {backend}, {time.perf_counter() - t0:.1f} s wall")
    return 0


#: One small handler per command: parse into a config, call one library function.
COMMANDS = {
    "compare": _cmd_compare,
    "claims": _cmd_claims,
    "sensing": _cmd_sensing,
    "report": _cmd_report,
    "bench": _cmd_bench,
    "tune-pid": _cmd_tune_pid,
    "evaluate": _cmd_evaluate,
    "render": _cmd_render,
    "check-video": _cmd_check_video,
    "make-dataset": _cmd_make_dataset,
    "train-vae": _cmd_train_vae,
    "sweep": _cmd_sweep,
    "sweep-report": _cmd_sweep_report,
    "gap": _cmd_gap,
    "envelope": _cmd_envelope,
    "linearize": _cmd_linearize,
    "identify": _cmd_identify,
    "list": _cmd_list,
    "check-controller": _cmd_check_controller,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; return the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # -h, or a bad argument (one line on stderr, status 2)
        return int(e.code or 0)
    try:
        refuse_bad_names(args)  # (light: the registries' names, nothing of their entries)
        from vaisdc_mj.sim.gl import check_environment
        from vaisdc_mj.studies.fanout import WorkerDied

        check_environment()  # a bad MUJOCO_GL is refused before anything imports mujoco
        return COMMANDS[args.command](args)
    except ConfigError as e:
        print(f"vaisdc-mj: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a full disk, a vanished directory: the machine's trouble, one line
        where = f" ({e.filename})" if e.filename else ""
        print(f"vaisdc-mj: error: {e.strerror or e}{where}", file=sys.stderr)
        return 1
    except (WorkerDied, sqlite3.OperationalError) as e:  # sqlite: "database or disk is full"
        print(f"vaisdc-mj: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("vaisdc-mj: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
