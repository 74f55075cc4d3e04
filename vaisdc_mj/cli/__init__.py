"""The ``vaisdc-mj`` command line.

Every user error (a bad name, value or file) ends with one line on stderr and
exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sqlite3
import sys
from collections.abc import Sequence
from typing import Any

from vaisdc_mj.model.threads import limit_blas_threads

limit_blas_threads()  # before numpy loads (the next import): one BLAS thread per process

from vaisdc_mj.model.errors import ConfigError  # noqa: E402

__all__ = ["main", "build_parser", "refuse_bad_names", "COMMANDS"]

from vaisdc_mj.cli import benching, learning, modelling, running, studying, sweeping  # noqa: E402
from vaisdc_mj.cli.options import Parser  # noqa: E402

#: The command groups, one module each: its parsers and its handlers.
GROUPS = (running, modelling, studying, sweeping, learning, benching)
#: Command name -> handler, filled by `build_parser`.
COMMANDS: dict[str, Any] = {}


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
        from vaisdc_mj.sim.suite import DOMAINS, task_names

        domain, name = task.split("/")
        if domain not in DOMAINS:
            raise ConfigError(f"unknown domain {domain!r}; expected one of: {', '.join(DOMAINS)}")
        tasks = task_names(domain)
        if name not in tasks:
            raise ConfigError(f"unknown task '{task}'; expected one of: {', '.join(tasks)}")


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``vaisdc-mj`` (every group's commands)."""
    p = Parser(
        prog="vaisdc-mj",
        description="Physics-validation testbed for the VAI-SDC deformation controller.",
    )
    sub = p.add_subparsers(dest="command", required=True)
    COMMANDS.clear()
    for group in GROUPS:
        COMMANDS.update(group.add_commands(sub))
    return p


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
        from vaisdc_mj.studies.runs.fanout import WorkerDied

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
