"""Docs that regenerate: marked blocks of the docs rebuilt from the results' JSON.

A block in a Markdown file reads::

    <!-- gen: NAME FILE -->
    ... (written by `regenerate`) ...
    <!-- /gen -->

``NAME`` is a renderer of `BLOCKS`, ``FILE`` a JSON file under the data folder
(``docs/data``: what `collect` copied there from a main job's or a bench's output,
with the provenance that stamps the block). `regenerate` rewrites every block;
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

__all__ = ["BLOCKS", "collect", "regenerate", "stale_blocks", "render_block"]

_BLOCK = re.compile(
    r"(?P<open><!-- gen: (?P<name>[a-z0-9-]+) (?P<src>[A-Za-z0-9_.-]+) -->)\n"
    r"(?P<body>.*?)\n?(?P<close><!-- /gen -->)",
    re.S,
)


def _stamp(data: dict[str, Any], command: str) -> str:
    code = data.get("code") or {}
    commit = str(code.get("commit") or "unknown")[:7] + (" (dirty)" if code.get("dirty") else "")
    mujoco = (data.get("versions") or {}).get("mujoco", "?")
    return f"(`{command}`, commit {commit}, MuJoCo {mujoco}; regenerate: `make docs`.)"


def _bench_sim(data: dict[str, Any]) -> str:
    # The closed loop against bare physics per chain and rung, from one `bench sim` run.
    head = (
        "chain",
        "rung",
        "integrator, step",
        "bare `mj_step`/s",
        "closed loop LQR / MPC, physics steps/s",
        "over bare, LQR / MPC",
        "real-time factor, LQR / MPC",
        "completed",
    )
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key in sorted(data["results"], key=lambda k: (data["results"][k]["segments"], k)):
        r = data["results"][key]
        lq, mp = r["closed_loop"]["lqr"], r["closed_loop"]["mpc"]
        integ = r["integrator"].removeprefix("mjINT_").lower()
        rows.append(
            f"| N = {r['segments']} ({key}) | {r['tissue']} | "
            f"{integ}, {1e3 * r['timestep']:g} ms | "
            f"{r['bare_mj_step_per_s']:,.0f} | {lq['physics_steps_per_s']:,.0f} / "
            f"{mp['physics_steps_per_s']:,.0f} | {lq['over_bare_mj_step']:.2f}x / "
            f"{mp['over_bare_mj_step']:.2f}x | {lq['real_time_factor']:.1f}x / "
            f"{mp['real_time_factor']:.1f}x | "
            f"{'yes' if lq['completed'] and mp['completed'] else 'no'} |"
        )
    met, tg = data.get("met", {}), data.get("targets", {})
    best = max(
        (
            r["closed_loop"]["mpc"]["real_time_factor"]
            for r in data["results"].values()
            if r["segments"] == 10 and r["tissue"] == "axial"
        ),
        default=None,
    )
    words = {True: "met", False: "not met", None: "not judged"}
    rows += [
        "",
        f"Targets: the default physics' closed loop at least "
        f"{tg.get('rtf_default_physics_n10_min', 10):g}x faster than real time at N = 10 (the "
        f"slower of LQR and MPC): {data.get('rtf_default_physics_n10') or 0:.1f}x, "
        f"**{words[met.get('rtf_default_physics_n10_min')]}**; MPC at "
        f"{tg.get('rtf_mpc_contact_n10_min', 200):g}x over any preset at N = 10: "
        f"{best or 0:.1f}x, **{words[met.get('rtf_mpc_contact_n10_min')]}**.",
    ]
    el = data.get("elastic_over_fixed")
    if el:
        r = el["ratios"]
        rows += [
            "",
            f"The elastic rung's physics against the fixed rung's (fixed's steps/s over "
            f"elastic's): bare {r['bare_mj_step']:.2f}, LQR {r['lqr']:.2f}, MPC {r['mpc']:.2f}; "
            f"goal at most {el['goal_max']:g}: **{'met' if el['met'] else 'not met'}**.",
        ]
    return "\n".join(rows + ["", _stamp(data, "vaisdc-mj bench sim")])


def _gap_rungs(data: dict[str, Any]) -> str:
    # The main job's closure per rung at N = 10 (runout), clamped base.
    rows = [
        "| controller | rung | design | IAE | gap closed | contact | felt - f rms (N) | stable |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in data["rows"]:
        v = r["variant"]
        if v.get("base") != "clamped" or "error" in r:
            continue
        contact = (
            "n/a"
            if r["contact_kept"] is None
            else ("kept" if r["contact_kept"] else f"{r['contact_fraction']:.0%}")
        )
        closed = "" if r["gap_closed"] is None else f"{r['gap_closed']:.1%}"
        felt = r.get("felt_force_rms_error")
        rows.append(
            f"| {r['controller'].upper()} | {v['tissue']} | {r['design']} | "
            f"{r['iae_mujoco']:.4g} | "
            f"{closed} | {contact} | {'n/a' if felt is None else format(felt, '.3g')} | "
            f"{'yes' if r['stable'] else 'no'} |"
        )
    ref = {r["iae_paper_plant"] for r in data["rows"] if "iae_paper_plant" in r}
    note = f"Paper plant IAE {min(ref):.4g}. " if ref else ""
    return "\n".join(rows + ["", note + _stamp(data, "vaisdc-mj report, gap stage")])


#: Block renderers by name: each takes its JSON document and returns the block's Markdown.
BLOCKS: dict[str, Callable[[dict[str, Any]], str]] = {
    "bench-sim": _bench_sim,
    "gap-rungs": _gap_rungs,
}


def render_block(name: str, data_dir: Path, src: str) -> str:
    """Block ``name``'s Markdown from ``data_dir / src``."""
    if name not in BLOCKS:
        raise ConfigError(f"doc block {name!r}; expected one of: {', '.join(BLOCKS)}")
    path = Path(data_dir) / src
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"doc block {name!r}: {str(path)!r} does not exist") from None
    except json.JSONDecodeError as e:
        raise ConfigError(f"doc block {name!r}: {str(path)!r} is not JSON: {e}") from None
    return BLOCKS[name](data)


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


def collect(
    data_dir: Path, *, report: Path | None = None, bench_sim: Path | None = None
) -> list[Path]:
    """Copy a main job's and a bench's JSON into ``data_dir`` (with their provenance)."""
    data_dir = Path(data_dir)
    data_dir.mkdir(parents=True, exist_ok=True)
    out = []
    if bench_sim is not None:
        doc = json.loads(Path(bench_sim).read_text())
        if doc.get("benchmark") != "sim":
            raise ConfigError(f"{str(bench_sim)!r} is not a `bench sim` record")
        path = data_dir / "bench_sim.json"
        path.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
        out.append(path)
    if report is not None:
        report = Path(report)
        gap, prov = report / "gap" / "runout" / "gap.json", report / "provenance.json"
        for p in (gap, prov):
            if not p.is_file():
                raise ConfigError(f"{str(report)!r} is not a main job's output: no {p.name}")
        p = json.loads(prov.read_text())
        doc = {"rows": json.loads(gap.read_text()), "code": p["code"], "versions": p["versions"]}
        path = data_dir / "gap_runout.json"
        path.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
        out.append(path)
    return out
