"""Design-model files: the kinds a file may name, and how each is written and read.

`save_design_model` writes a tabulated, model-set, full-state or history model as JSON
(format ``vaisdc-mj-design-model``, version 1); `load_design_model` reads one back,
every entry checked (finite, bounded, the shapes its kind needs), with one-line errors
naming the file and the entry. ``DESIGN_MODELS`` is the door: each kind's description,
how it is built from a plant's design values (the paper's) or read from a file. The
kinds themselves are `vaisdc_mj.model.design`'s.

Example:
    >>> sorted(DESIGN_MODELS)[:2]
    ['full-state', 'history']
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vaisdc_mj.model.design import (
    STATE_SENSORS,
    DesignModel,
    FullStateDesignModel,
    HistoryDesignModel,
    ModelSet,
    PaperDesignModel,
    TabulatedDesignModel,
    model_set,
)
from vaisdc_mj.model.errors import ConfigError, check_choice
from vaisdc_mj.model.params import U_MAX, ModelParams

__all__ = [
    "DESIGN_MODELS",
    "DesignEntry",
    "save_design_model",
    "load_design_model",
    "FILE_FORMAT",
    "FILE_VERSION",
]

#: Format tag and version of a design-model file (`save_design_model`).
FILE_FORMAT = "vaisdc-mj-design-model"
#: The largest |entry| of a design model's Ad, Bd or forces accepted from a file: a discrete
#: model of one control period has entries of order one; beyond this, Riccati solvers fail.
_MAX_ENTRY = 1e6
FILE_VERSION = 1


def save_design_model(model: TabulatedDesignModel | FullStateDesignModel, path: str | Path) -> Path:
    """Write ``model`` as a versioned JSON file (atomically)."""
    from vaisdc_mj.model.provenance import write_json

    path = Path(path)
    write_json(path, _document(model))
    return path


def _document(model: TabulatedDesignModel | FullStateDesignModel) -> dict[str, Any]:
    # A model's file document; a model set's carries its members' documents.
    doc = {
        "format": FILE_FORMAT,
        "version": FILE_VERSION,
        "kind": model.kind,
        "dt": model.dt,
        "forces": model.forces.tolist(),
        "Ad": model.Ad.tolist(),
        "Bd": model.Bd.tolist(),
        "u_min": model.u_min,
        "u_max": model.u_max,
        "meta": model.meta,
    }
    if isinstance(model, HistoryDesignModel):
        doc["lags"] = model.lags
    if isinstance(model, FullStateDesignModel):
        doc |= {"x0": model.x0.tolist(), "C": model.C.tolist(), "states": list(model.states)}
    if model.outputs:
        doc["outputs"] = {k: v.tolist() for k, v in model.outputs.items()}
    if isinstance(model, ModelSet):
        doc["labels"] = list(model.labels)
        doc["members"] = [_document(m) for m in model.members]
    return doc


#: The deepest nesting a design-model file may have (its own files reach 4 levels).
MAX_JSON_DEPTH = 32


def _depth(doc: Any, limit: int = MAX_JSON_DEPTH + 1) -> int:
    # The nesting depth of a JSON document, counted up to ``limit`` only.
    depth, level = 0, [doc]
    while level and depth < limit:
        nxt = []
        for v in level:
            if isinstance(v, dict):
                nxt.extend(v.values())
            elif isinstance(v, list):
                nxt.extend(x for x in v if isinstance(x, dict | list))
        if not nxt:
            break
        depth, level = depth + 1, nxt
    return depth


def load_design_model(path: str | Path) -> DesignModel:
    """Read a design-model file through ``DESIGN_MODELS`` (its ``kind`` picks the reader).

    A wrong format, version, kind, shape or a NaN is a one-line `ConfigError`. The
    model is parsed once per process and file version (path, size, modification
    time): a command that hands it to several runs or workers reads it once.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"design model {str(path)!r} does not exist")
    st = path.stat()
    return _load_cached(str(path), st.st_size, st.st_mtime_ns)


@functools.lru_cache(maxsize=32)
def _load_cached(path: str, size: int, mtime_ns: int) -> DesignModel:

    where = f"design model {path!r}"
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ConfigError(f"{where} is not JSON: {e}") from None
    except RecursionError:
        raise ConfigError(f"{where} is nested too deeply to be a design model") from None
    if _depth(doc) > MAX_JSON_DEPTH:
        raise ConfigError(f"{where} is nested deeper than {MAX_JSON_DEPTH} levels")
    if not isinstance(doc, dict) or doc.get("format") != FILE_FORMAT:
        raise ConfigError(f"{where} is not a {FILE_FORMAT} file")
    if doc.get("version") != FILE_VERSION:
        raise ConfigError(f"{where} has version {doc.get('version')!r}; expected {FILE_VERSION}")
    kind = doc.get("kind")
    readers = [k for k, e in DESIGN_MODELS.items() if e.read is not None]
    if not isinstance(kind, str):
        raise ConfigError(f"{where} is malformed: kind={kind!r}")
    check_choice(f"{where} kind", kind, readers)
    return DESIGN_MODELS[kind].read(doc, path)


def _read_tabulated(doc: dict[str, Any], path: str) -> TabulatedDesignModel:
    # A table of ZOH pairs per force (`save_design_model`'s layout), every entry checked.
    where = f"design model {path!r}"
    try:
        forces = np.asarray(doc["forces"], dtype=float)
        Ad, Bd = np.asarray(doc["Ad"], dtype=float), np.asarray(doc["Bd"], dtype=float)
        dt = float(doc["dt"])
        kind = str(doc["kind"])
        lo, hi = float(doc.get("u_min", -U_MAX)), float(doc.get("u_max", U_MAX))
    except (KeyError, TypeError, ValueError) as e:
        raise ConfigError(f"{where} is malformed: {e}") from None
    n = forces.shape[0] if forces.ndim == 1 else -1
    if n < 1 or Ad.shape != (n, 4, 4) or Bd.shape != (n, 4):
        raise ConfigError(
            f"{where}: shapes forces {forces.shape}, Ad {Ad.shape}, Bd {Bd.shape}; "
            "expected (n,), (n, 4, 4), (n, 4)"
        )
    _check_entries(where, (("forces", forces), ("Ad", Ad), ("Bd", Bd)))
    outputs = _read_outputs(where, doc.get("outputs", {}), n, 4)
    meta = _check_scalars(where, path, dt, lo, hi, forces, doc)
    for a in (forces, Ad, Bd, *outputs.values()):
        a.setflags(write=False)  # shared by every run of the process (the loader's cache)
    return TabulatedDesignModel(forces, Ad, Bd, dt, kind, lo, hi, meta, outputs)


def _read_model_set(doc: dict[str, Any], path: str) -> ModelSet:
    # The nominal's table at the top, each member's document under "members".
    where = f"design model {path!r}"
    members, labels = doc.get("members"), doc.get("labels")
    if not isinstance(members, list) or not isinstance(labels, list):
        raise ConfigError(f"{where}: a model set needs lists 'members' and 'labels'")
    models = []
    for i, m in enumerate(members):
        if not isinstance(m, dict) or m.get("kind") not in ("identified", "linearized"):
            kind = m.get("kind") if isinstance(m, dict) else type(m).__name__
            raise ConfigError(
                f"{where}: members[{i}] is a {kind!r} model; expected identified or linearized"
            )
        models.append(_read_tabulated(m, f"{path}#members[{i}]"))
    nominal = _read_tabulated({**doc, "kind": "identified"}, path)
    if models and not (
        np.array_equal(nominal.Ad, models[0].Ad)
        and np.array_equal(nominal.forces, models[0].forces)
    ):
        raise ConfigError(f"{where}: its own tables are not members[0]'s (the nominal)")
    return model_set(models, labels, {"source": path})


def _read_outputs(where: str, table: Any, n: int, nx: int) -> dict[str, np.ndarray]:
    # A tabulated model's output rows: {sensor: (n, 4)}, for sensors beyond z's entries.
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: outputs={table!r}; expected {{sensor: rows}}")
    out = {}
    for name, rows in table.items():
        if name in STATE_SENSORS or not isinstance(name, str):
            raise ConfigError(f"{where}: outputs.{name}: {name!r} reads z itself; remove it")
        try:
            a = np.asarray(rows, dtype=float)
        except (TypeError, ValueError) as e:
            raise ConfigError(f"{where}: outputs.{name} is malformed: {e}") from None
        if a.shape != (n, nx):
            raise ConfigError(f"{where}: outputs.{name} has shape {a.shape}; expected ({n}, {nx})")
        _check_entries(where, ((f"outputs.{name}", a),))
        out[name] = a
    return out


def _read_full_state(doc: dict[str, Any], path: str) -> FullStateDesignModel:
    # `save_design_model`'s layout plus x0, C and the state names, every entry checked.
    where = f"design model {path!r}"
    try:
        forces = np.asarray(doc["forces"], dtype=float)
        Ad, Bd = np.asarray(doc["Ad"], dtype=float), np.asarray(doc["Bd"], dtype=float)
        x0, C = np.asarray(doc["x0"], dtype=float), np.asarray(doc["C"], dtype=float)
        states = tuple(str(v) for v in doc["states"])
        dt = float(doc["dt"])
        lo, hi = float(doc.get("u_min", -U_MAX)), float(doc.get("u_max", U_MAX))
    except (KeyError, TypeError, ValueError) as e:
        raise ConfigError(f"{where} is malformed: {e}") from None
    n = forces.shape[0] if forces.ndim == 1 else -1
    nx = len(states)
    if (
        n < 1
        or nx < 1
        or Ad.shape != (n, nx, nx)
        or Bd.shape != (n, nx)
        or x0.shape != (n, nx)
        or C.shape != (4, nx)
    ):
        raise ConfigError(
            f"{where}: shapes forces {forces.shape}, Ad {Ad.shape}, Bd {Bd.shape}, x0 {x0.shape}, "
            f"C {C.shape} for {nx} states; expected (n,), (n, nx, nx), (n, nx), (n, nx), (4, nx)"
        )
    _check_entries(where, (("forces", forces), ("Ad", Ad), ("Bd", Bd), ("x0", x0), ("C", C)))
    meta = _check_scalars(where, path, dt, lo, hi, forces, doc)
    outputs = _read_outputs(where, doc.get("outputs", {}), n, nx)
    for a in (forces, Ad, Bd, x0, C, *outputs.values()):
        a.setflags(write=False)
    if doc.get("kind") == "history":
        lags = doc.get("lags")
        if isinstance(lags, bool) or not isinstance(lags, int) or 3 * lags - 1 != nx:
            raise ConfigError(f"{where}: lags={lags!r}; expected an integer with 3 lags - 1 = {nx}")
        return HistoryDesignModel(forces, Ad, Bd, x0, C, dt, states, lo, hi, meta, lags=lags)
    return FullStateDesignModel(forces, Ad, Bd, x0, C, dt, states, lo, hi, meta, outputs)


def _check_entries(where: str, arrays: tuple[tuple[str, np.ndarray], ...]) -> None:
    for name, a in arrays:
        if not np.all(np.isfinite(a)):
            raise ConfigError(f"{where}: {name} holds a value that is not finite")
        big = float(np.max(np.abs(a)))
        if big > _MAX_ENTRY:
            raise ConfigError(
                f"{where}: {name} holds {big:.3g}; expected entries within +-{_MAX_ENTRY:g} "
                "(a discrete model of a control period)"
            )


def _check_scalars(
    where: str, path: str, dt: float, lo: float, hi: float, forces: np.ndarray, doc: dict[str, Any]
) -> dict[str, Any]:
    # The period, bounds and force nodes; returns the meta table with its source.
    for name, v in (("dt", dt), ("u_min", lo), ("u_max", hi)):
        if not math.isfinite(v):
            raise ConfigError(f"{where}: {name}={v!r} is not finite")
    if not (0 < dt <= 1.0 and np.all(forces > 0) and np.all(np.diff(forces) > 0) and lo < hi):
        raise ConfigError(
            f"{where}: expected 0 < dt <= 1 s, increasing forces > 0 and u_min < u_max"
        )
    meta = doc.get("meta") or {}
    if not isinstance(meta, dict):
        raise ConfigError(f"{where}: meta is a {type(meta).__name__}; expected a table (object)")
    meta = dict(meta)
    meta.setdefault("source", path)
    return meta


@dataclass(frozen=True)
class DesignEntry:
    """One registered kind of design model.

    Attributes:
        description: One line for ``vaisdc-mj list``.
        build: ``build(params)``: the model from a plant's design values (None: the kind
            exists only as a file).
        read: ``read(doc, path)``: the model from a design-model file's JSON document
            (None: the kind is never a file).
    """

    description: str
    build: Callable[[ModelParams], DesignModel] | None = None
    read: Callable[[dict[str, Any], str], DesignModel] | None = None


#: The design models, by kind. ``paper`` (the default) is built from a plant's design
#: values; the others are read from design-model files, which name their kind.
DESIGN_MODELS: dict[str, DesignEntry] = {
    "paper": DesignEntry("the paper's linearised model (built from M, m, l)", PaperDesignModel),
    "identified": DesignEntry(
        "ZOH pairs per force fitted to a plant's runs (vaisdc-mj identify)", read=_read_tabulated
    ),
    "linearized": DesignEntry(
        "ZOH pairs per force of a plant's linearisation, from a file", read=_read_tabulated
    ),
    "full-state": DesignEntry(
        "a plant's full linearisation per force, for full-state controllers "
        "(the oracle: vaisdc-mj linearize --save-model)",
        read=_read_full_state,
    ),
    "model-set": DesignEntry(
        "identified models at a parameter range's vertices, nominal first, for the LQR's "
        "min-max design (vaisdc-mj identify --vertices)",
        read=_read_model_set,
    ),
    "history": DesignEntry(
        "an ARX model of any order per force in its shift state (vaisdc-mj identify --order)",
        read=_read_full_state,
    ),
}
