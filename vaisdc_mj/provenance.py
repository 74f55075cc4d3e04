"""Provenance of results: package versions, config hashes and atomic JSON writing.

The bottom layer: it imports nothing of the project but `configtools`, so any
module (controllers, the VAE, the drivers) can record what produced a result.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from vaisdc_mj.configtools import to_plain

__all__ = ["versions", "write_json", "config_hash", "write_provenance"]


def versions() -> dict[str, str]:
    """Versions of the interpreter and the numerical packages (recorded with results)."""
    import numpy
    import osqp
    import scipy

    from vaisdc_mj import __version__

    return {
        "vaisdc_mj": __version__,
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "osqp": osqp.__version__,
    }


def config_hash(cfg: Mapping[str, Any]) -> str:
    """SHA-256 of a config's canonical JSON (sorted keys, no whitespace)."""
    text = json.dumps(to_plain(cfg), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as sorted, indented JSON, atomically (no partial file is left)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(to_plain(obj), indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def write_provenance(path: Path, command: str, config: Mapping[str, Any], seed: int | None) -> Path:
    """Write ``{command, config, config_hash, seed, versions}`` to ``path`` (JSON).

    Every command saves one next to its output, so a result can be re-made from it.
    """
    cfg = to_plain(dict(config))
    write_json(
        path,
        {
            "command": command,
            "config": cfg,
            "config_hash": config_hash(cfg),
            "seed": seed,
            "versions": versions(),
        },
    )
    return Path(path)
