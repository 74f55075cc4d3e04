"""VAE-MPC against MPC on the paper scenarios, and a defined counterpart of Table 2.

Iteration counts are comparable: every QP-based variant runs with
``check_termination=1`` at the same tolerances. A warm start of a convex QP
solved to tolerance changes the time, not the answer: energy differences can
only come from ``prior`` (it changes the QP) and ``amortized`` (no QP at all).

Step times are wall clock on a shared machine, so the computation verdict is not
taken from one run: each variant's controller is called again on its run's own
observations in `TIMING_ROUNDS` interleaved rounds (every variant once per round,
the order reversed every other round), and the verdict holds only if the variant is
faster than the shifted-plan MPC in every round. A single run had read 190 us for the
shifted-plan MPC where other runs read 130 us, and five verdicts flipped with it.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from vaisdc_mj.controllers.base import Observation
from vaisdc_mj.model.params import U_MAX
from vaisdc_mj.sim.scenarios import get_scenario
from vaisdc_mj.studies.runs.experiment import CompareConfig, config_controller, run_compare

__all__ = [
    "VARIANTS",
    "TIMING_ROUNDS",
    "compare_vae",
    "replay",
    "vae_claims",
    "active_set_scores",
    "vae_markdown",
    "solver_markdown",
]

PRIOR_WEIGHTS = (0.1, 1.0, 10.0)


SOLVERS = ("daqp", "osqp")


def VARIANTS(checkpoint: str, mlp: str | None = None) -> dict[str, tuple[str, dict[str, Any]]]:  # noqa: N802
    """Label -> (controller, overrides) of the compared variants, per QP solver.

    For each solver: MPC cold, MPC warm-started from the shifted previous plan and
    its duals (the strongest non-learned warm start), VAE-MPC warm (OSQP: the
    decoder's primal; DAQP: the working set of the bounds it touches) and warm+dual
    (the decoder's primal and the duals it implies). Then the learned prior at three
    weights and the amortized decoder (no QP), and the amortized MLP when given.
    """
    ct = {"check_termination": 1}
    out: dict[str, tuple[str, dict[str, Any]]] = {}
    for sv in SOLVERS:
        out[f"mpc {sv} (cold)"] = ("mpc", {**ct, "solver": sv, "warm_start": "none"})
        out[f"mpc {sv} (shifted plan)"] = ("mpc", {**ct, "solver": sv, "warm_start": "shifted"})
        out[f"vae-mpc {sv} warm"] = ("vae-mpc", {**ct, "solver": sv, "checkpoint": checkpoint})
        out[f"vae-mpc {sv} warm+dual"] = (
            "vae-mpc",
            {**ct, "solver": sv, "checkpoint": checkpoint, "mode": "warm-dual"},
        )
    for lam in PRIOR_WEIGHTS:
        out[f"vae-mpc daqp prior {lam:g}"] = (
            "vae-mpc-prior",
            {**ct, "checkpoint": checkpoint, "prior_weight": lam},
        )
    out["vae-mpc amortized"] = ("vae-mpc-amortized", {"checkpoint": checkpoint})
    if mlp is not None:
        out["mlp amortized"] = ("vae-mpc-amortized", {"checkpoint": mlp})
    return out


#: Interleaved rounds of timing behind each computation verdict (`compare_vae`).
TIMING_ROUNDS = 3


def replay(cfg: CompareConfig, plant: Any, tr: Any) -> tuple[np.ndarray, np.ndarray]:
    """A fresh controller of ``cfg`` called on the observations of its own run ``tr``.

    Returns each call's wall time (s) and command. On a noise-free scenario (the paper
    scenarios) the controller sees the states the run recorded, and its internal state
    (a warm start's previous plan) follows the run's path: the commands are the run's
    (``tr.u_command``), which the tests check.
    """
    sc = cfg.scenario
    ctrl = config_controller(cfg, cfg.controllers[0], plant)
    ctrl.reset()
    n = len(tr.f_measured)
    times, commands = np.empty(n), np.empty(n)
    for k in range(n):
        t = float(tr.t[k])
        obs = Observation(
            t=t,
            z=tr.z[k].copy(),
            f_measured=float(tr.f_measured[k]),
            f_preview=sc.force.preview(t, sc.dt, ctrl.preview_steps),
        )
        t0 = time.perf_counter()
        commands[k], _ = ctrl(obs)
        times[k] = time.perf_counter() - t0
    return times, commands


def compare_vae(
    checkpoint: str,
    out: Path | None = None,
    seed: int | None = None,
    mlp: str | None = None,
    plant: str = "paper",
    plant_settings: Any = None,
    timing_rounds: int = TIMING_ROUNDS,
) -> dict[str, Any]:
    """Metrics and timings of every variant on both paper scenarios (on ``plant``).

    Each row holds the run's metrics, its median controller call
    (``step_time_median_us``) and, with ``timing_rounds``, the median call in each
    interleaved timing round (``step_time_rounds_us``: see the module's docstring).
    """
    from vaisdc_mj.sim.plants import PLANTS, make_plant

    settings = plant_settings if plant_settings is not None else PLANTS[plant].settings()
    results: dict[str, Any] = {}
    for sc_name in ("linear", "runout"):
        sc = get_scenario(sc_name, seed=seed)
        rows, runs = {}, {}
        for label, (name, ov) in VARIANTS(checkpoint, mlp).items():
            cfg = CompareConfig(
                scenario=sc,
                controllers=(name,),
                overrides=((name, tuple(sorted(ov.items()))),),
                plant=plant,
                plant_settings=settings,
            )
            metrics, trajs = run_compare(cfg, None, figures=False)
            m = metrics["controllers"][name]
            tr = trajs[name]
            rows[label] = {**m, "step_time_median_us": float(np.median(tr.step_time) * 1e6)}
            runs[label] = (cfg, tr)
        if timing_rounds:
            the_plant = make_plant(plant, settings)
            labels = list(runs)
            for r in range(timing_rounds):
                for label in labels if r % 2 == 0 else labels[::-1]:
                    cfg, tr = runs[label]
                    times, _ = replay(cfg, the_plant, tr)
                    rows[label].setdefault("step_time_rounds_us", []).append(
                        float(np.median(times) * 1e6)
                    )
        results[sc_name] = rows
    return results


def vae_claims(results: dict[str, Any]) -> list[dict[str, Any]]:
    """Verdicts: about 17% less energy, higher accuracy, less online computation."""
    rows = []
    for sc, variants in results.items():
        for label, m in variants.items():
            if not label.startswith(("vae-mpc", "mlp")):
                continue
            sv = next((v for v in SOLVERS if f" {v} " in f"{label} "), "daqp")
            cold, shifted = variants[f"mpc {sv} (cold)"], variants[f"mpc {sv} (shifted plan)"]
            e = m["energy"] / cold["energy"] if cold["energy"] else None
            iae = m["iae"] / cold["iae"] if cold["iae"] else None
            if "step_time_rounds_us" in m:  # the ratio in each round; its median
                ratios = [
                    a / b
                    for a, b in zip(
                        m["step_time_rounds_us"], shifted["step_time_rounds_us"], strict=True
                    )
                ]
            else:
                ratios = [m["step_time_median_us"] / shifted["step_time_median_us"]]
            t_ratio = float(np.median(ratios))
            it_ratio = (
                m["iterations_mean"] / cold["iterations_mean"] if cold["iterations_mean"] else None
            )
            ok = bool(m["stable"])
            # Ratios within 0.1% of 1 are solver noise, not an improvement.
            rows.append(
                {
                    "scenario": sc,
                    "variant": label,
                    "solver": sv,
                    "iterations_ratio_vs_shifted": (
                        m["iterations_mean"] / shifted["iterations_mean"]
                        if shifted["iterations_mean"]
                        else None
                    ),
                    "energy_ratio": e,
                    "energy_verdict": _verdict(ok, e is not None and e <= 0.83),
                    "iae_ratio": iae,
                    "accuracy_verdict": _verdict(ok, iae is not None and iae < 0.999),
                    "step_time_ratio_vs_shifted": t_ratio,
                    "step_time_ratio_range": [min(ratios), max(ratios)],
                    "iterations_ratio_vs_cold": it_ratio,
                    # Faster in every round, not in their median only.
                    "computation_verdict": _verdict(ok, max(ratios) < 1.0),
                    "stable": m["stable"],
                }
            )
    return rows


def _num(v: float | None) -> str:
    return "undefined" if v is None else f"{v:.3f}"


def _ratio_text(r: dict[str, Any]) -> str:
    # The median ratio, with its range over the timing rounds when there were several.
    lo, hi = r.get("step_time_ratio_range", [None, None])
    med = f"{r['step_time_ratio_vs_shifted']:.2f}"
    return med if lo is None or lo == hi else f"{med} [{lo:.2f}, {hi:.2f}]"


def _verdict(stable: bool, holds: bool) -> str:
    if not stable:
        return "does not hold (unstable)"
    return "holds" if holds else "does not hold"


def active_set_scores(
    decoder, dataset, u_max: float = U_MAX, tol: float = 1e-3
) -> dict[str, float]:
    """Table 2's counterpart on the validation set, with definitions.

    Per step and per input of the sequence, "at a bound" means ``|u| >= u_max - tol``
    (tol = 1e-3 N for the MPC's sequence; the decoder's sequence is judged after
    clipping, with the same rule). Accuracy, precision and recall of the decoder's
    at-bound prediction; reconstruction RMSE (N) and R^2 of the whole sequence.
    """
    v = dataset.is_val
    T = dataset.sequence[v]
    P = np.clip(decoder.batch(dataset.condition[v]), -u_max, u_max)
    truth = np.abs(T) >= u_max - tol
    pred = np.abs(P) >= u_max - tol
    tp = int(np.sum(truth & pred))
    fp = int(np.sum(~truth & pred))
    fn = int(np.sum(truth & ~pred))
    tn = int(np.sum(~truth & ~pred))
    ss = float(np.sum((T - T.mean(0)) ** 2))
    return {
        "accuracy": (tp + tn) / truth.size,
        # None where undefined (no predicted, or no actual, at-bound inputs).
        "precision": tp / (tp + fp) if tp + fp else None,
        "recall": tp / (tp + fn) if tp + fn else None,
        "positives": int(truth.sum()),
        "predicted_positives": int(pred.sum()),
        "rmse": float(np.sqrt(np.mean((P - T) ** 2))),
        "r2": 1.0 - float(np.sum((P - T) ** 2)) / ss if ss else None,
        "steps": int(v.sum()),
    }


def solver_markdown(results: dict[str, Any], title: str) -> str:
    """Iterations and step time of each warm start, per solver (a compact table)."""
    lines = [
        f"### {title}",
        "",
        "| scenario | variant | mean QP iterations | step time (us) | energy | IAE | stable | contact kept |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for sc, variants in results.items():
        for label, m in variants.items():
            if "prior" in label:
                continue
            kept = m.get("contact_kept")
            lines.append(
                f"| {sc} | {label} | {m['iterations_mean']:.1f} | {m['step_time_median_us']:.0f} | "
                f"{m['energy']:.3f} | {m['iae']:.4f} | {'yes' if m['stable'] else 'no'} | "
                f"{'n/a' if kept is None else ('yes' if kept else 'no')} |"
            )
    return "\n".join(lines) + "\n"


def vae_markdown(
    results: dict[str, Any], claims: list[dict[str, Any]], table2: dict[str, float]
) -> str:
    """The VAE rows of the report and of claims.md."""
    lines = [
        "| scenario | variant | energy | IAE | settling (s) | mean QP iterations | step time (us) | stable |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for sc, variants in results.items():
        for label, m in variants.items():
            st = "never" if m["settling_time"] is None else f"{m['settling_time']:.2f}"
            lines.append(
                f"| {sc} | {label} | {m['energy']:.3f} | {m['iae']:.4f} | {st} | "
                f"{m['iterations_mean']:.1f} | {m['step_time_median_us']:.0f} | {'yes' if m['stable'] else 'no'} |"
            )
    lines += [
        "",
        "| scenario | variant | energy / MPC (paper: 0.83) | IAE / MPC (< 1) | step time / MPC shifted (< 1 in every round) | "
        "iterations / MPC cold | verdicts (energy, accuracy, computation) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in claims:
        it = (
            "n/a"
            if r["iterations_ratio_vs_cold"] is None
            else f"{r['iterations_ratio_vs_cold']:.2f}"
        )
        lines.append(
            f"| {r['scenario']} | {r['variant']} | {r['energy_ratio']:.3f} | {r['iae_ratio']:.3f} | "
            f"{_ratio_text(r)} | {it} | {r['energy_verdict']}, {r['accuracy_verdict']}, "
            f"{r['computation_verdict']} |"
        )
    lines += [
        "",
        "Warm starts do not change the QP's answer (same energy as MPC to solver tolerance); energy "
        "differences come from `prior` (the learned prior changes the QP) and `amortized` (no QP).",
        "",
        "Table 2 counterpart (validation set; paper: accuracy 0.935, precision 0.901, recall 0.865, "
        "undefined there): per input of the sequence, is it at a bound (|u| >= 10 N - 1e-3)?",
        "",
        f"VAE at the prior mean: accuracy {table2['accuracy']:.3f}, precision {_num(table2['precision'])}, "
        f"recall {_num(table2['recall'])} ({table2['positives']} at-bound inputs of {table2['steps'] * 10}); "
        f"reconstruction RMSE {table2['rmse']:.3f} N, R^2 {_num(table2['r2'])}.",
    ]
    mlp = table2.get("mlp")
    if mlp:
        lines += [
            "",
            f"MLP of the decoder's size (the amortized reference): accuracy {mlp['accuracy']:.3f}, "
            f"precision {_num(mlp['precision'])}, recall {_num(mlp['recall'])}; RMSE {mlp['rmse']:.3f} N, "
            f"R^2 {_num(mlp['r2'])}.",
        ]
    lines += ["", WARM_START_NOTE]
    return "\n".join(lines) + "\n"


#: What a learned warm start can and cannot buy, per solver (the rows above measure it).
WARM_START_NOTE = (
    "What a learned warm start can buy: OSQP warm-started with a primal alone takes as many "
    "iterations as cold (its ADMM iterates need the duals too), so `warm` cannot pay on OSQP; "
    "`warm+dual` gives it the duals the decoder's sequence implies (KKT on the bounds it "
    "touches), which pays only as far as the decoder's active set is right. DAQP needs about "
    "one iteration from a cold start on this QP (its working set is usually empty or one "
    "bound), so no warm start can save 30% of its iterations; its step time is the condensing "
    "and the Python around a 2-3 us solve, which a decoder call only adds to."
)
