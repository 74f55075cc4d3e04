"""Provenance of results: versions, the code's commit, config hashes, atomic JSON.

The bottom layer: it imports nothing of the project but `configtools` and `errors`,
so any module (controllers, the VAE, the drivers) can record what produced a result.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import platform
import subprocess
from collections.abc import Callable, Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

from vaisdc_mj.model.configtools import to_plain
from vaisdc_mj.model.errors import ConfigError

__all__ = [
    "PACKAGES",
    "versions",
    "code_revision",
    "fingerprint",
    "environment",
    "EnvironmentChanged",
    "check_environment",
    "write_json",
    "config_hash",
    "write_provenance",
    "write_table",
    "write_atomic",
    "write_text",
    "flatten",
]

#: The distributions whose versions shape a number (physics, solvers, compiled kernels,
#: the VAE) or a frame; each is recorded with every result.
PACKAGES = ("mujoco", "dm-control", "numpy", "scipy", "osqp", "daqp", "numba", "torch")


def versions() -> dict[str, str]:
    """Versions of the interpreter, the package and every distribution of `PACKAGES`.

    Read from the installed metadata (importing torch or mujoco is not needed), once
    per process; each call returns its own copy, so a caller may edit it. A
    distribution that is not installed is recorded as "absent". With them
    ``blas_threads``, the BLAS's thread count (`vaisdc_mj.model.threads`), which shapes
    numbers in their last bits.

    Example:
        >>> sorted(versions())[:4]
        ['blas_threads', 'daqp', 'dm-control', 'mujoco']
    """
    return dict(_versions())


def code_revision() -> dict[str, Any]:
    """The code's git commit and whether the checkout has uncommitted changes.

    ``{"commit": None, "dirty": None}`` when the package does not run from a git
    checkout (an installed wheel) or git is missing. Asked of git once per process.
    """
    return dict(_code_revision())


@functools.lru_cache(maxsize=1)
def _versions() -> dict[str, str]:
    from vaisdc_mj import __version__
    from vaisdc_mj.model.threads import blas_threads

    out = {"vaisdc_mj": __version__, "python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "absent"
    # Not a version, but it shapes numbers in their last bits (vaisdc_mj.model.threads).
    out["blas_threads"] = blas_threads()
    return out


@functools.lru_cache(maxsize=1)
def _code_revision() -> dict[str, Any]:
    root = Path(__file__).resolve().parents[2]
    none = {"commit": None, "dirty": None}
    if not (root / ".git").exists():
        return none
    try:
        head = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        status = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return none
    return {"commit": head, "dirty": bool(status.strip())}


def fingerprint(vers: Mapping[str, str] | None = None) -> str:
    """A short hash of `versions` (the environment): 12 hex digits.

    The commit is not part of it: code changes are what a resumed sweep is for, an
    engine or solver release is not.
    """
    vers = versions() if vers is None else vers
    text = json.dumps(dict(vers), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def environment() -> dict[str, Any]:
    """``{"versions", "fingerprint", "code"}``: what produced a result."""
    return {"versions": versions(), "fingerprint": fingerprint(), "code": code_revision()}


class EnvironmentChanged(ConfigError):
    """Results made under another environment would be mixed with this one's."""


def check_environment(
    where: str, found: Mapping[str, Mapping[str, str]], *, allow: bool = False
) -> None:
    """Refuse to add to results made under other environments (unless ``allow``).

    Args:
        where: What holds the results (named in the message).
        found: Fingerprint -> versions of the results already there.
        allow: Mix them anyway (``--allow-env-change``).

    Raises:
        EnvironmentChanged: One line naming the versions that differ.
    """
    mine = fingerprint()
    others = {fp: v for fp, v in found.items() if fp != mine}
    if not others or allow:
        return
    fp, theirs = sorted(others.items())[0]
    now = versions()
    diff = [
        f"{k} {theirs.get(k, '?')} -> {now.get(k, '?')}"
        for k in sorted(set(now) | set(theirs))
        if theirs.get(k) != now.get(k)
    ]
    what = ", ".join(diff) if diff else "versions not recorded"
    raise EnvironmentChanged(
        f"{where} holds results made under environment {fp} and this one is {mine} ({what}): "
        "use a new output, or pass --allow-env-change to mix them"
    )


def config_hash(cfg: Mapping[str, Any]) -> str:
    """SHA-256 of a config's canonical JSON (sorted keys, no whitespace)."""
    text = json.dumps(to_plain(cfg), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def write_atomic(path: Path, write: Callable[[Path], None]) -> Path:
    """``write(tmp)`` to a temporary name beside ``path``, then rename it to ``path``.

    A reader sees the whole file or none; on any failure the temporary is removed and
    an I/O error names ``path`` (a full disk's ``OSError`` often names no file).

    Example:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp())
        >>> write_atomic(d / "a.txt", lambda tmp: tmp.write_text("hi")).read_text()
        'hi'
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.partial")
    try:
        write(tmp)
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise OSError(e.errno, e.strerror or str(e), str(path)) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_text(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (`write_atomic`)."""
    return write_atomic(path, lambda tmp: tmp.write_text(text))


def write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as sorted, indented JSON, atomically (no partial file is left)."""
    text = json.dumps(to_plain(obj), indent=2, sort_keys=True) + "\n"
    write_atomic(path, lambda tmp: tmp.write_text(text))


def write_provenance(
    path: Path,
    command: str,
    config: Mapping[str, Any],
    seed: int | None,
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``{command, config, config_hash, seed, versions, fingerprint, code, plugins}``.

    Every command saves one next to its output, so a result can be re-made from it;
    ``plugins`` lists the installed plug-ins per door (name, target, distribution and
    version: `vaisdc_mj.model.plugins.installed_plugins`). ``extra``: more top-level
    keys, facts of the output itself (a clip's frames and size), outside the config hash.
    """
    from vaisdc_mj.model.plugins import installed_plugins

    cfg = to_plain(dict(config))
    write_json(
        path,
        {
            "command": command,
            "config": cfg,
            "config_hash": config_hash(cfg),
            "seed": seed,
            **environment(),
            "plugins": installed_plugins(),
            **to_plain(dict(extra or {})),
        },
    )
    return Path(path)


def flatten(row: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """One table row from a nested record: ``{"a": {"b": 1}}`` -> ``{"a.b": 1}``.

    Lists become their JSON text (a table cell holds one value).

    Example:
        >>> flatten({"name": "lqr", "metrics": {"iae": 0.5, "stable": True}, "u": [1, 2]})
        {'name': 'lqr', 'metrics.iae': 0.5, 'metrics.stable': True, 'u': '[1, 2]'}
    """
    out: dict[str, Any] = {}
    for key, value in row.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + "."))
        elif isinstance(value, list | tuple):
            out[name] = json.dumps(to_plain(value))
        else:
            out[name] = to_plain(value)
    return out


def write_table(stem: Path, rows: list[Mapping[str, Any]]) -> list[Path]:
    """Write ``rows`` (flattened) as ``stem.csv`` and ``stem.parquet``, each atomically.

    The columns are the union of the rows' keys, in first-seen order; a missing cell is
    empty (null in Parquet). A column mixing kinds of values (numbers and text) is
    written as text in Parquet. Returns the two paths.
    """
    import csv
    import io

    import pyarrow as pa
    import pyarrow.parquet as pq

    flat = [flatten(r) for r in rows]
    cols: dict[str, None] = {}
    for r in flat:
        cols.update(dict.fromkeys(r))
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(cols), lineterminator="\n")
    w.writeheader()
    w.writerows(flat)
    csv_path, pq_path = stem.with_suffix(".csv"), stem.with_suffix(".parquet")
    _atomic_bytes(csv_path, buf.getvalue().encode())
    data = {}
    for c in cols:
        values = [r.get(c) for r in flat]
        kinds = {type(v) for v in values if v is not None}
        if len(kinds - {int, float}) > 0 and len(kinds) > 1:
            values = [None if v is None else str(v) for v in values]
        elif kinds == {int, float}:
            values = [None if v is None else float(v) for v in values]
        data[c] = values
    sink = pa.BufferOutputStream()
    pq.write_table(pa.table(data), sink)
    _atomic_bytes(pq_path, sink.getvalue().to_pybytes())
    return [csv_path, pq_path]


def _atomic_bytes(path: Path, data: bytes) -> None:
    write_atomic(path, lambda tmp: tmp.write_bytes(data))
