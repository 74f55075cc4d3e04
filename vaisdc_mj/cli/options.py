"""The argument types and the options several commands share (light: no numpy, MuJoCo, torch)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any, NoReturn

from vaisdc_mj.model.errors import ConfigError


def seed_arg(text: str) -> int:
    """An argparse type: a seed, an integer >= 0."""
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


def int_in(lo: int, hi: int = MAX_COUNT):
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


positive_int = int_in(1)


nonnegative_int = int_in(0)


def grid_size(text: str) -> int:
    """An argparse type: a fine grid's force count, 0 (none) or 2 to `MAX_GRID`."""
    v = int_in(0, MAX_GRID)(text)
    if v == 1:
        raise argparse.ArgumentTypeError(
            f"invalid value {text!r}; a grid needs at least 2 forces (0: none)"
        )
    return v


def path_arg(text: str) -> Path:
    """An argparse type: a path, not empty (``Path("")`` would be the working directory)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"invalid path {text!r}; expected a file or folder name")
    return Path(text)


class DefaultsFormatter(argparse.HelpFormatter):
    """Each option's help ends with its default, unless the help already says it."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (
            action.option_strings
            and "default" not in text.lower()
            and default not in (None, False, argparse.SUPPRESS)
        ):
            text += " (default: %(default)s)"
        return text


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit status 2): the bad value and what is allowed."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", DefaultsFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        """Exit with status 2 and one line: the bad value and what is allowed."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} -h)\n")


def chain_options(p: argparse.ArgumentParser) -> None:
    """The MuJoCo chain's options, the same on every command (parsed by `chain_table`)."""
    from vaisdc_mj.model.vocabulary import BASES, TISSUE_MODES

    p.add_argument("--segments", type=positive_int, default=None, help="chain segments N")
    p.add_argument("--tissue", default=None, help=f"{' or '.join(TISSUE_MODES)} (default first)")
    p.add_argument("--base", default=None, help=f"base hinge: {' or '.join(BASES)} (default first)")
    p.add_argument(
        "--model",
        type=path_arg,
        default=None,
        help="your own tool MJCF (a copy of models/soft_tool/soft_tool.xml with your values; "
        "its scene.xml beside it, else the package's). Default: the package's tool",
    )
    physical_options(p)


#: The chain's physical values settable on every command that builds it: flag -> unit.
PHYSICAL = {
    "bending_stiffness": "EI, N m^2",
    "damping_ratio": "first-mode damping ratio of the tool clamped at its base",
    "tool_mass": "kg",
    "tissue_stiffness": "N/m",
    "tissue_damping": "N s/m",
    "tissue_friction": "Coulomb mu",
    "tissue_young": "elastic rung: Young's modulus, Pa",
    "tissue_poisson": "elastic rung: Poisson's ratio, in (0, 0.5)",
    "tissue_radius": "elastic rung: the tip sphere's radius, m",
    "tissue_relaxation_time": "elastic rung: relaxation time, s",
}


def number_arg(text: str) -> float:
    """An argparse type: a finite number (its range is the plant's to check)."""
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"invalid value {text!r}; expected a finite number")
    return v


def physical_options(p: argparse.ArgumentParser) -> None:
    """The chain's physical values (None: the MJCF's), and a config file's ``[plant]``."""
    for key, unit in PHYSICAL.items():
        p.add_argument(
            f"--{key.replace('_', '-')}",
            type=number_arg,
            default=None,
            help=f"{key} ({unit}); default: the MJCF's",
        )


def plant_table(args: argparse.Namespace) -> dict[str, Any]:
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


def chain_table(args: argparse.Namespace) -> dict[str, Any]:
    """The chain options given, for `plant_options` or a suite task's keyword arguments."""
    keys = ("segments", "tissue", "base", *PHYSICAL)
    table = {k: v for k in keys if (v := getattr(args, k, None)) is not None}
    if getattr(args, "model", None) is not None:
        table["model"] = str(args.model)
    return table


def design_arg(args: argparse.Namespace) -> Any:
    """The ``--design-model`` file's model, read once here at the edge (None: not given)."""
    if getattr(args, "design_model", None) is None:
        return None
    from vaisdc_mj.model.design_files import load_design_model

    return load_design_model(args.design_model)


def pool_options(p: argparse.ArgumentParser, no_batch: str) -> None:
    """``--workers``, ``--scheduler`` and ``--no-batch`` (its help: ``no_batch``)."""
    p.add_argument(
        "--workers", type=positive_int, default=None, help="local processes (default: cores)"
    )
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (HOST:PORT)")
    p.add_argument("--no-batch", action="store_true", help=no_batch)


def env_option(p: argparse.ArgumentParser) -> None:
    """``--allow-env-change``: resume results made under another environment."""
    p.add_argument(
        "--allow-env-change",
        action="store_true",
        help="resume results made under other versions (MuJoCo, solvers, Python), mixing them",
    )


def check_env(db: Path, args: argparse.Namespace) -> None:
    """Refuse, before any write, to add to ``db`` if another environment made its results."""
    from vaisdc_mj.model.provenance import check_environment
    from vaisdc_mj.studies.runs.sweep import db_environments

    check_environment(f"database {str(db)!r}", db_environments(db), allow=args.allow_env_change)
