"""Audit of the paper's headline claims on the paper's own model.

Claims (abstract and section 4), MPC against PID:

* ``convergence``: convergence time reduced by 50% (settling time of theta,
  absolute band ``settling_band``);
* ``deformation_error``: deformation error reduced by 75% (IAE of theta);
* ``energy``: input energy one sixth of PID's (``int u^2 dt``);
* ``smoothness``: smoother control input (input total variation lower).

Each claim is measured on both paper scenarios against the paper-literal PID
(the paper's behaviour) and against the fair PID (tuned for the MPC's own
cost), and gets a verdict: ``holds``, ``does not hold`` or ``undefined`` (a
quantity does not exist, e.g. MPC never settles). A PID that never settles
within the run gives a lower bound on the reduction, stated as such.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.model.provenance import write_json, write_text
from vaisdc_mj.sim.scenarios import get_scenario
from vaisdc_mj.studies.runs.experiment import CompareConfig, run_compare

__all__ = [
    "CLAIMS",
    "audit",
    "check_audit_inputs",
    "evaluate_claims",
    "claims_markdown",
    "BASELINES",
]

BASELINES = ("pid-literal", "pid")
CLAIM_CONTROLLERS = ("pid-literal", "pid", "mpc")

CLAIMS: dict[str, dict[str, Any]] = {
    "convergence": {
        "text": "MPC reduces the convergence time by 50% against PID",
        "metric": "settling_time",
        "paper": 0.5,
        "kind": "reduction",
    },
    "deformation_error": {
        "text": "MPC lowers the deformation error (IAE of theta) by 75% against PID",
        "metric": "iae",
        "paper": 0.75,
        "kind": "reduction",
    },
    "energy": {
        "text": "MPC consumes one sixth of PID's input energy",
        "metric": "energy",
        "paper": 1.0 / 6.0,
        "kind": "ratio",
    },
    "smoothness": {
        "text": "MPC gives smoother control inputs than PID (input total variation)",
        "metric": "input_tv",
        "paper": 1.0,
        "kind": "ratio_below",
    },
}


def _judge(claim: dict[str, Any], mpc: dict[str, Any], pid: dict[str, Any]) -> dict[str, Any]:
    key = claim["metric"]
    a, b = mpc.get(key), pid.get(key)
    out: dict[str, Any] = {"mpc": a, "pid": b, "bound": None}
    if claim["kind"] == "reduction":
        if a is None:
            return {
                **out,
                "measured": None,
                "verdict": "undefined",
                "why": f"MPC {key} is undefined",
            }
        if b is None:
            duration = pid.get("duration")
            if key == "settling_time" and duration:
                lower = 1.0 - a / duration
                verdict = "holds" if lower >= claim["paper"] else "undefined"
                return {
                    **out,
                    "measured": lower,
                    "bound": "lower",
                    "verdict": verdict,
                    "why": "PID never settled within the run: the reduction is at least this",
                }
            return {
                **out,
                "measured": None,
                "verdict": "undefined",
                "why": f"PID {key} is undefined",
            }
        if b == 0:
            return {**out, "measured": None, "verdict": "undefined", "why": f"PID {key} is zero"}
        measured = 1.0 - a / b
        verdict = "holds" if measured >= claim["paper"] else "does not hold"
        return {**out, "measured": measured, "verdict": verdict, "why": ""}
    if a is None or b is None or b == 0:
        return {
            **out,
            "measured": None,
            "verdict": "undefined",
            "why": f"{key} is undefined or zero",
        }
    measured = a / b
    ok = measured <= claim["paper"] if claim["kind"] == "ratio" else measured < claim["paper"]
    return {**out, "measured": measured, "verdict": "holds" if ok else "does not hold", "why": ""}


def evaluate_claims(results: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Judge every claim for each scenario in ``results`` (scenario -> metrics.json)."""
    rows = []
    for scenario, res in results.items():
        ctrls = res["controllers"]
        for cid, claim in CLAIMS.items():
            for base in BASELINES:
                j = _judge(claim, ctrls["mpc"], ctrls[base])
                rows.append(
                    {
                        "claim": cid,
                        "text": claim["text"],
                        "metric": claim["metric"],
                        "kind": claim["kind"],
                        "paper": claim["paper"],
                        "scenario": scenario,
                        "baseline": base,
                        **j,
                    }
                )
    return rows


def _fmt(v: Any, kind: str) -> str:
    if v is None:
        return "n/a"
    if kind == "reduction":
        return f"{100 * v:.1f}%"
    return f"{v:.3g}"


def claims_markdown(rows: list[dict[str, Any]]) -> str:
    """The claims table as Markdown."""
    lines = [
        "| claim | scenario | against | paper | measured | MPC | PID | verdict |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        kind = r["kind"]
        paper = _fmt(r["paper"], kind) if kind != "ratio_below" else "< 1"
        meas = _fmt(r["measured"], kind)
        if r.get("bound") == "lower":
            meas = ">= " + meas
        lines.append(
            f"| {r['claim']} | {r['scenario']} | {r['baseline']} | {paper} | {meas} | "
            f"{_fmt(r['mpc'], 'x')} | {_fmt(r['pid'], 'x')} | {r['verdict']} |"
        )
    return "\n".join(lines) + "\n"


def check_audit_inputs(vae: Path | None, data: Path | None, mlp: Path | None) -> None:
    """Read the VAE checkpoint, its dataset and the MLP's; a bad one is a `ConfigError`.

    ``data`` and ``mlp`` serve the VAE rows only: either without ``vae`` is an error.
    """
    if vae is None:
        given = [f"--{n}" for n, v in (("data", data), ("mlp", mlp)) if v is not None]
        if given:
            raise ConfigError(f"{' and '.join(given)} serve the VAE-MPC rows: give --vae too")
        return
    from vaisdc_mj.controllers.decoder import load_decoder

    load_decoder(str(vae))
    if mlp is not None:
        load_decoder(str(mlp))
    if data is not None:
        from vaisdc_mj.studies.vae.dataset import load_dataset

        load_dataset(data)


def audit(
    out: Path,
    *,
    seed: int | None = None,
    progress: Callable[[str], None] | None = None,
    vae: Path | None = None,
    data: Path | None = None,
    mlp: Path | None = None,
) -> list[dict[str, Any]]:
    """Run both paper scenarios, judge the claims, write ``claims.json`` and ``claims.md``.

    With a VAE checkpoint (and its dataset), the VAE-MPC claims are judged too.
    """
    check_audit_inputs(vae, data, mlp)  # before any run: a bad file loses no work
    results = {}
    for name in ("linear", "runout"):
        cfg = CompareConfig(scenario=get_scenario(name, seed=seed), controllers=CLAIM_CONTROLLERS)
        metrics, _ = run_compare(cfg, out / name, figures=False, progress=progress)
        results[name] = metrics
    rows = evaluate_claims(results)
    record: dict[str, Any] = {"claims": rows, "definitions": CLAIMS}
    vae_md = ""
    if vae is not None:
        from vaisdc_mj.controllers.decoder import load_decoder
        from vaisdc_mj.studies.vae.dataset import load_dataset
        from vaisdc_mj.studies.vae.evaluation import (
            active_set_scores,
            compare_vae,
            vae_claims,
            vae_markdown,
        )

        if progress:
            progress("VAE-MPC variants")
        res = compare_vae(str(vae), seed=seed, mlp=None if mlp is None else str(mlp))
        vrows = vae_claims(res)
        table2 = {}
        if data is not None:
            ds = load_dataset(data)
            table2 = active_set_scores(load_decoder(str(vae)), ds)
            if mlp is not None:
                table2["mlp"] = active_set_scores(load_decoder(str(mlp)), ds)
        record["vae"] = {"variants": res, "claims": vrows, "table2": table2, "checkpoint": str(vae)}
        vae_md = "\n## VAE-MPC against MPC\n\n" + vae_markdown(res, vrows, table2) if table2 else ""
    write_json(out / "claims.json", record)
    header = (
        "# Claims audit on the paper model\n\n"
        "Measured on the paper model (corrected eq. 9) with the presets of the README. "
        "`reduction` = 1 - MPC/PID; `ratio` = MPC/PID. Against `pid-literal` (the paper's "
        "unsaturated PID behaviour) and `pid` (a PID tuned for the MPC's own cost).\n\n"
    )
    write_text(out / "claims.md", header + claims_markdown(rows) + vae_md)
    return rows
