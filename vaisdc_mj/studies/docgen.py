"""Docs that regenerate: marked blocks of the docs rebuilt from the results' JSON.

A block in a Markdown file reads::

    <!-- gen: NAME FILE -->
    ... (written by `regenerate`) ...
    <!-- /gen -->

``NAME`` is a renderer of `BLOCKS` (`vaisdc_mj.studies.docblocks`), ``FILE`` a JSON
file under the data folder, or several joined with ``+`` (``docs/data``: what `collect`
copied there from a main job's, a bench's or a study's output, with the provenance that
stamps the block). `regenerate` rewrites every block;
`stale_blocks` names those whose text differs from what their JSON gives (the docs
test holds it empty).
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.studies.docblocks import BENCH_BLOCKS, BLOCKS

__all__ = ["BLOCKS", "collect", "regenerate", "stale_blocks", "render_block"]

_BLOCK = re.compile(
    r"(?P<open><!-- gen: (?P<name>[a-z0-9-]+) (?P<src>[A-Za-z0-9_.+-]+) -->)\n"
    r"(?P<body>.*?)\n?(?P<close><!-- /gen -->)",
    re.S,
)


def _load(name: str, path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"doc block {name!r}: {str(path)!r} does not exist") from None
    except json.JSONDecodeError as e:
        raise ConfigError(f"doc block {name!r}: {str(path)!r} is not JSON: {e}") from None


def render_block(name: str, data_dir: Path, src: str) -> str:
    """Block ``name``'s Markdown from ``data_dir / src``.

    ``src`` may join several files with ``+``: the renderer then gets them as
    ``parts`` (by file name), stamped with the first one's provenance.
    """
    if name not in BLOCKS:
        raise ConfigError(f"doc block {name!r}; expected one of: {', '.join(BLOCKS)}")
    files = src.split("+")
    docs = {f: _load(name, Path(data_dir) / f) for f in files}
    if len(files) == 1:
        return BLOCKS[name](docs[files[0]])
    first = docs[files[0]]
    stamp = {"code": first.get("code"), "versions": first.get("versions")}
    return BLOCKS[name]({"parts": docs, **stamp})


def _each(docs: Path) -> list[Path]:
    return sorted(p for p in Path(docs).glob("*.md"))


def stale_blocks(docs: Path, data_dir: Path) -> list[str]:
    """``file:name`` of every block whose text is not what its JSON gives."""
    stale = []
    for path in _each(docs):
        for m in _BLOCK.finditer(path.read_text()):
            want = render_block(m["name"], data_dir, m["src"])
            if m["body"].strip() != want.strip():
                stale.append(f"{path.name}:{m['name']}")
    return stale


def regenerate(docs: Path, data_dir: Path) -> list[str]:
    """Rewrite every block of ``docs/*.md`` from its JSON; the blocks rewritten."""
    done = []
    for path in _each(docs):
        text = path.read_text()
        parts, at = [], 0
        for m in _BLOCK.finditer(text):
            body = render_block(m["name"], data_dir, m["src"])
            parts += [text[at : m.start()], f"{m['open']}\n\n{body}\n\n{m['close']}"]
            at = m.end()
            done.append(f"{path.name}:{m['name']}")
        new = "".join([*parts, text[at:]])
        if new != text:
            path.write_text(new)
    return done


#: What `collect` takes from a main job's output: the data file, its source in the output
#: and the key it is kept under.
REPORT_FILES: dict[str, tuple[str, str | None]] = {
    "gap_runout.json": ("gap/runout/gap.json", "rows"),
    "claims.json": ("claims/claims.json", "claims"),
    "vae_claims.json": ("claims/claims.json", "vae"),
    "gap_linear.json": ("gap/linear/gap.json", "rows"),
    "randomized.json": ("randomized.json", None),  # (None: the record itself)
    "transfer_runout.json": ("gap/runout/transfer.json", None),
    "sensing_report.json": ("sensing/sensing.json", None),
}


def _gap_study(folder: Path, stamp: dict[str, Any]) -> dict[str, dict[str, Any]]:
    # A `gap --close` output of one scenario preset: its rows by N, or its transfer matrix.
    cfg = stamp.get("config") or {}
    runs = cfg.get("runs") or []
    presets = {(r.get("scenario") or {}).get("preset") for r in runs}
    if len(presets) != 1 or None in presets:
        raise ConfigError(
            f"--study {str(folder)!r}: a gap study of one scenario preset is expected, got "
            f"{sorted(map(str, presets))}"
        )
    (preset,) = presets

    def listed(key: str, of: str = "plant") -> str:
        got = {str(r[of][key]) if of else str(r[key]) for r in runs}
        return ",".join(
            sorted(got, key=lambda v: (not v.isdigit(), int(v) if v.isdigit() else 0, v))
        )

    command = (
        f"vaisdc-mj gap --close --scenario {preset} --controllers {listed('controller', '')} "
        f"--segments {listed('segments')} --base {listed('base')} --tissue {listed('tissue')}"
    )
    if cfg.get("transfer"):
        doc = json.loads(_study_file(folder, "transfer.json").read_text())
        return {f"transfer_{preset}_all.json": {**doc, "command": f"{command} --transfer"}}
    rows = json.loads(_study_file(folder, "gap.json").read_text())
    order = str(cfg.get("order", "4"))
    doc = {"scenario": preset, "rows": rows, "order": order}
    if len({r["plant"]["segments"] for r in runs}) > 1:  # the gap over N
        return {f"gap_segments_{preset}.json": {**doc, "command": command}}
    # one chain, its rungs: a closure with the redesign's model order
    return {f"gap_{preset}_order{order}.json": {**doc, "command": f"{command} --order {order}"}}


def _linearize_study(folder: Path, stamp: dict[str, Any]) -> dict[str, dict[str, Any]]:
    # A `linearize` output: poles, gains and closed loops per force.
    doc = json.loads(_study_file(folder, "linearize.json").read_text())
    segments = ((doc.get("config") or {}).get("plant") or {}).get("segments")
    return {f"linearize_N{segments}.json": doc}


def _identify_study(folder: Path, stamp: dict[str, Any]) -> dict[str, dict[str, Any]]:
    # An `identify --order auto` output: every order's holdout residual, per rung.
    doc = json.loads(_study_file(folder, "order.json").read_text())
    plant = (stamp.get("config") or {}).get("plant") or {}
    tissue = plant.get("tissue") or "axial"
    return {f"identify_order_{tissue}.json": {**doc, "tissue": tissue, "plant": plant}}


def _envelope_study(folder: Path, stamp: dict[str, Any]) -> dict[str, dict[str, Any]]:
    # An `envelope` output: each controller's limits, on one plant.
    doc = json.loads(_study_file(folder, "envelope.json").read_text())
    cfg = doc.get("config") or {}
    name = str(cfg.get("plant", "plant"))
    if cfg.get("plant") == "mujoco":
        name += f"_N{(cfg.get('plant_settings') or {}).get('segments')}"
    if cfg.get("seeds"):
        name += f"_seeds{cfg['seeds']}"
    return {f"envelope_{name}.json": doc}


def _sensing_study(folder: Path, stamp: dict[str, Any]) -> dict[str, dict[str, Any]]:
    # A `sensing` output: the estimation gap per design and sensor set.
    doc = json.loads(_study_file(folder, "sensing.json").read_text())
    cfg = stamp.get("config") or {}
    segs = (cfg.get("plant") or {}).get("segments")
    oracle = "_oracle" if cfg.get("oracle") else ""
    return {f"sensing_N{segs}{oracle}.json": {**doc, "config": cfg}}


def _compare_study(folder: Path, stamp: dict[str, Any]) -> dict[str, dict[str, Any]]:
    # A `compare` output: each controller's metrics on one plant and scenario.
    doc = json.loads(_study_file(folder, "metrics.json").read_text())
    cfg = stamp.get("config") or {}
    name = str(cfg.get("plant"))
    if cfg.get("plant") == "mujoco":
        name += f"_N{(cfg.get('plant_settings') or {}).get('segments')}"
    sc = cfg.get("scenario") or {}
    if any(sc.get("sensor_noise") or []):
        name += "_noisy"
    ctrls = cfg.get("controllers") or []
    if len(ctrls) == 1:  # one controller: it and, for an estimating one, what it reads
        sensors = (
            ((cfg.get("controller_settings") or {}).get(ctrls[0]) or {}).get("kalman") or {}
        ).get("sensors")
        name += f"_{ctrls[0]}" + (f"-{'.'.join(sensors)}" if sensors else "")
    # A sensor model in the scenario names itself: channel, setting and value.
    for channel, model in sorted((sc.get("sensors") or {}).items()):
        for key, value in sorted(model.items()):
            if value not in (None, 0, 0.0):
                name += f"_{channel}-{key}{value:g}"
    return {f"compare_{name}.json": {**doc, "config": cfg}}


def _study_file(folder: Path, name: str) -> Path:
    path = Path(folder) / name
    if not path.is_file():
        raise ConfigError(f"--study {str(folder)!r}: no {name}")
    return path


#: The study commands whose outputs the docs take in (`collect`), by the command's name.
STUDIES: dict[str, Callable[[Path, dict[str, Any]], dict[str, dict[str, Any]]]] = {
    "gap": _gap_study,
    "linearize": _linearize_study,
    "identify": _identify_study,
    "envelope": _envelope_study,
    "sensing": _sensing_study,
    "compare": _compare_study,
}


def _study(folder: Path) -> dict[str, dict[str, Any]]:
    # A study's output folder: its data files' names and documents, stamped.
    stamp = json.loads(_study_file(folder, "provenance.json").read_text())
    command = stamp.get("command")
    if command not in STUDIES:
        raise ConfigError(
            f"--study {str(folder)!r} is the output of {command!r}; expected one of: "
            f"{', '.join(STUDIES)}"
        )
    found = STUDIES[command](Path(folder), stamp)
    stamped = {"code": stamp["code"], "versions": stamp["versions"]}
    return {n: {**d, **stamped} for n, d in found.items()}


def collect(
    data_dir: Path,
    *,
    report: Path | None = None,
    benches: tuple[Path, ...] = (),
    studies: tuple[Path, ...] = (),
) -> list[Path]:
    """Copy a main job's, the benches' and studies' JSON into ``data_dir``.

    A bench record goes to ``bench_WHAT.json`` (``WHAT`` its ``benchmark``); a main job's
    files (`REPORT_FILES`) go under their names, stamped with the job's provenance; a
    study's output (`STUDIES`: a ``gap --close`` over N goes to
    ``gap_segments_SCENARIO.json``, with ``--transfer`` to ``transfer_SCENARIO_all.json``,
    a ``linearize`` to ``linearize_NSEGMENTS.json``, an ``identify --order auto`` to
    ``identify_order_RUNG.json``).
    """
    data_dir = Path(data_dir)
    docs: dict[Path, dict[str, Any]] = {}
    for folder in studies:
        for name, doc in _study(folder).items():
            docs[data_dir / name] = doc
    for bench in benches:
        try:
            doc = json.loads(Path(bench).read_text())
        except (OSError, json.JSONDecodeError) as e:
            msg = " ".join(str(e).split())
            raise ConfigError(f"--bench {str(bench)!r} is not readable JSON: {msg}") from None
        what = doc.get("benchmark") if isinstance(doc, dict) else None
        if what not in BENCH_BLOCKS:
            raise ConfigError(
                f"{str(bench)!r} is not a bench record the docs use (its benchmark: {what!r}; "
                f"expected one of: {', '.join(BENCH_BLOCKS)})"
            )
        docs[data_dir / f"bench_{what}.json"] = doc
    if report is not None:
        report = Path(report)
        prov = report / "provenance.json"
        wanted = [prov, *(report / src for src, _ in REPORT_FILES.values())]
        for p in wanted:
            if not p.is_file():
                raise ConfigError(f"{str(report)!r} is not a main job's output: no {p.name}")
        stamp = json.loads(prov.read_text())
        for name, (src, key) in REPORT_FILES.items():
            data = json.loads((report / src).read_text())
            if key is None:
                doc = dict(data)
            else:
                doc = {key: data[key] if isinstance(data, dict) and key in data else data}
            docs[data_dir / name] = {**doc, "code": stamp["code"], "versions": stamp["versions"]}
    data_dir.mkdir(parents=True, exist_ok=True)  # (every input read before any write)
    for path, doc in docs.items():
        path.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    return list(docs)
