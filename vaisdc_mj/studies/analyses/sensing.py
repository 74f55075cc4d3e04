"""The estimation gap and sensor selection: what a controller loses when it reads only sensors.

`sensing_study` runs, on seeded scenarios with noisy sensors, each design (the paper's
and, given a design-model file, the redesigned one) with the full design state (the
LQR, its rates noise-free) and behind the Kalman filter on each sensor set (`lqg`
with those sensors). Per design and sensor set: the IAE's interquartile mean with a
95% bootstrap interval over the seeds, its ratio to the full-state IAE, and the
smallest sensor set within `WITHIN` of full state (the sensor-selection table).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vaisdc_mj.controllers.kalman import SENSOR_STD
from vaisdc_mj.model.design import STATE_SENSORS
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.model.provenance import write_text
from vaisdc_mj.sim.sensors import CURVATURE
from vaisdc_mj.studies.runs.sweep import (
    build_run,
    config_hash,
    iae_over_runs,
    read_results,
    run_sweep,
)

__all__ = [
    "SENSOR_SETS",
    "NOISE",
    "WITHIN",
    "consistency",
    "sensing_runs",
    "sensing_study",
    "sensing_markdown",
]

#: The sensor sets tried, smallest first and, among sets of one size, the simpler
#: instrument first (a strain gauge before fibre Bragg gratings). The chord alone cannot
#: see x (refused); the base moment needs a design model that carries its output row
#: (an identified one), so the paper design runs without it.
SENSOR_SETS: tuple[tuple[str, ...], ...] = (
    ("encoder",),
    ("encoder", "base-moment"),
    ("encoder", "curvature-1"),
    ("encoder", "chord"),
    ("encoder", "chord", "base-moment"),
    ("encoder", *CURVATURE),
)
#: The sensors' noise in the scenario (x, theta; the rates are not measured).
NOISE = (1e-4, 2e-3, 0.0, 0.0)
#: The base-moment channel's noise (N m): the filter's default.
MOMENT_STD = SENSOR_STD["base-moment"]
#: Each curvature station's noise (1/m): the filter's default.
CURVATURE_STD = SENSOR_STD[CURVATURE[0]]
#: The sensor models of the channels beyond the scenario's ``sensor_noise``.
STD = {c: SENSOR_STD[c] for c in ("base-moment", *CURVATURE)}
#: A sensor set is enough when its IAE IQM is within this fraction of the full state's.
WITHIN = 0.10


# (label, design-model file, its sensing sets, the filter's noise model)
Design = tuple[str, "str | None", "tuple[tuple[str, ...] | None, ...]", str]


def _designs(design_file: str | None, oracle_file: str | None) -> list[Design]:
    # (label, design-model file, its sensing sets): the paper's, the redesign's, the
    # oracle's (a full-state model: its LQR reads the plant's full state, its LQG
    # estimates it from the sensors). Each file is read once, here.
    out = [("paper-designed", None)]
    if design_file is not None:
        out.append(("redesigned", design_file))
    if oracle_file is not None:
        out.append(("oracle", oracle_file))
    return [(label, file, _sets(file), "assumed") for label, file in out]


def sensing_runs(
    plant: dict[str, Any],
    scenario: str,
    seeds: Sequence[int],
    design_file: str | None,
    oracle_file: str | None = None,
    duration: float | None = None,
) -> list[dict[str, Any]]:
    """Every (design, sensing, seed) run, each checked before any runs.

    Refused in one line: an unknown scenario, an oracle file that is not a full-state
    model, any run the study could not build.

    ``duration``: the runs' length (s); None: the scenario preset's.
    """
    from vaisdc_mj.sim.scenarios import get_scenario

    get_scenario(scenario)
    if oracle_file is not None:
        from vaisdc_mj.model.design_files import load_design_model

        if (kind := load_design_model(oracle_file).kind) != "full-state":
            raise ConfigError(
                f"--oracle {oracle_file!r} is a {kind!r} model; expected a "
                "full-state one (vaisdc-mj linearize --save-model)"
            )
    return _runs(plant, scenario, seeds, _designs(design_file, oracle_file), duration)


def _runs(
    plant: dict[str, Any],
    scenario: str,
    seeds: Sequence[int],
    designs: list[Design],
    duration: float | None = None,
) -> list[dict[str, Any]]:
    runs = []
    for _, file, sets, noise in designs:
        for sensors in sets:
            for s in seeds:
                cfg: dict[str, Any] = {
                    "controller": "lqr" if sensors is None else "lqg",
                    "plant": plant,
                    "scenario": {
                        "preset": scenario,
                        "sensor_noise": list(NOISE),
                        # (models of the channels the set reads only: one channel's
                        # noise draws then leave another's readings as they were)
                        "sensors": {c: {"std": STD[c]} for c in sensors or () if c in STD},
                    },
                    "seed": int(s),
                    "gap": False,
                }
                if duration is not None:
                    cfg["scenario"]["duration"] = float(duration)
                if sensors is not None:
                    kalman: dict[str, Any] = {"sensors": list(sensors)}
                    if noise != "assumed":  # (the assumed runs' hashes as before)
                        kalman["noise"] = noise
                    cfg["controllers"] = {"lqg": {"kalman": kalman}}
                if file is not None:
                    cfg["design"] = {"file": file}
                build_run(cfg)
                runs.append(cfg)
    return runs


def _sets(design_file: str | None) -> tuple[tuple[str, ...] | None, ...]:
    # The full state (None), then the sensor sets the design can express: the paper's
    # reads z only; another has a sensor's rows where its plant has the sensor (a chain
    # of 2 segments has no middle curvature station).
    from vaisdc_mj.model.design_files import load_design_model

    have = set(STATE_SENSORS)
    if design_file is not None:
        model = load_design_model(design_file)
        have |= set(getattr(model, "outputs", {}))
    return (None, *(s for s in SENSOR_SETS if set(s) <= have))


def sensing_study(
    plant: dict[str, Any],
    out: Path,
    *,
    scenario: str = "runout",
    seeds: Sequence[int] = tuple(range(8)),
    design_file: str | None = None,
    oracle_file: str | None = None,
    workers: int = 1,
    step: Callable[[int, int, str], None] | None = None,
    allow_env_change: bool = False,
    duration: float | None = None,
    noise: Sequence[str] = ("assumed",),
) -> tuple[Path, dict[str, Any]]:
    """Run the study into ``out/sensing.sqlite``; write ``sensing.json`` and ``sensing.md``.

    ``duration``: the runs' length (s); None: the scenario preset's. ``noise``: the
    filters' noise models: ``assumed`` (`KalmanSettings`' defaults) and/or
    ``identified``, fitted per sensor set to a calibration run (`calibrate_noise`) of
    each design read from a file, written to ``out/<design>-noise.json``.

    Long: the noise calibration, the runs per design and sensor set and the consistency
    statistics share one store and one pass over the runs.
    """
    from vaisdc_mj.model.provenance import write_json

    if len(seeds) < 2:
        raise ConfigError(f"--seeds {len(seeds)}: the intervals need at least 2 seeds")
    noise = check_noise(noise, design_file, oracle_file)
    # (the assumed rows always run: the full-state references and the calibration's start)
    designs = _designs(design_file, oracle_file)
    fits: dict[str, list[dict[str, Any]]] = {}
    if "identified" in noise:
        for label, file, sets, _ in list(designs):
            if file is None:
                continue
            path, fits[label] = calibrate_noise(
                plant, scenario, file, sets, duration, out / f"{label}-noise.json"
            )
            designs.append(
                (label, str(path), tuple(s for s in sets if s is not None), "identified")
            )
    runs = _runs(plant, scenario, seeds, designs, duration)
    db = out / "sensing.sqlite"
    run_sweep(
        runs, db, name="sensing", workers=workers, progress=step, allow_env_change=allow_env_change
    )
    by_hash = {r["hash"]: r for r in read_results(db)}
    rows = []
    refs: dict[str, dict[str, Any]] = {}  # each design's full-state row
    for design, file, sets, kind in designs:
        full_row = refs.get(design, {})
        full = full_row.get("iae")
        for sensors in sets:
            group = [
                by_hash[config_hash(c)]
                for c in runs
                if c.get("design", {}).get("file") == file
                and (c["controller"] == "lqr") == (sensors is None)
                and (
                    sensors is None or c["controllers"]["lqg"]["kalman"]["sensors"] == list(sensors)
                )
            ]
            whole = "full state (x noise-free)" if design == "oracle" else "full state"
            row = {
                "design": design,
                "sensing": whole if sensors is None else ", ".join(sensors),
                "noise": None if sensors is None else kind,
                **iae_over_runs(group),
            }
            if sensors is not None:
                row["consistency"] = consistency(group)
            st = row["iae"]
            if sensors is None:
                full, full_row = st, row
                refs[design] = row
            elif st is not None and full is not None:
                row["over_full_state"] = st["iqm"] / full["iqm"]
                # Enough: within WITHIN of a full-state reference that is itself stable on
                # every seed, and stable on every seed too.
                row["enough"] = (
                    row["over_full_state"] <= 1.0 + WITHIN
                    and not row["unstable"]
                    and not row["failed"]
                    and not full_row["unstable"]
                )
            rows.append(row)
    selection = {}
    for design in {r["design"] for r in rows}:
        ref = next(r for r in rows if r["design"] == design and r["sensing"].startswith("full"))
        ok = [
            r for r in rows if r["design"] == design and r.get("enough") and r["noise"] == noise[0]
        ]
        selection[design] = {  # (SENSOR_SETS: smallest first)
            "sensors": ok[0]["sensing"] if ok else None,
            "full_state_unstable": ref["unstable"],
        }
    record = {
        "plant": plant,
        "scenario": scenario,
        "seeds": list(seeds),
        "noise": list(NOISE),
        "moment_noise": MOMENT_STD,
        "curvature_noise": CURVATURE_STD,
        "within": WITHIN,
        "rows": rows,
        "smallest_enough": selection,
        "filter_noise": list(noise),
        "identified_noise": fits,
    }
    write_json(out / "sensing.json", record)
    from vaisdc_mj.model.provenance import write_table

    write_table(out / "sensing", rows)
    path = out / "sensing.md"
    write_text(path, sensing_markdown(record))
    return path, record


def check_noise(
    noise: Sequence[str], design_file: str | None, oracle_file: str | None
) -> tuple[str, ...]:
    """The filters' noise models, checked: distinct names of `NOISE_MODELS`.

    ``identified`` needs a design read from a file (the paper's model carries no noise).
    """
    from vaisdc_mj.controllers.kalman import NOISE_MODELS
    from vaisdc_mj.model.errors import check_choice

    noise = tuple(noise)
    if not noise or len(set(noise)) != len(noise):
        raise ConfigError(
            f"--noise {','.join(noise)!r}: expected distinct names of {', '.join(NOISE_MODELS)}"
        )
    for n in noise:
        check_choice("--noise", n, NOISE_MODELS)
    if "identified" in noise and design_file is None and oracle_file is None:
        raise ConfigError(
            "--noise identified needs --design-model (or --oracle): the paper's "
            "model carries no identified noise"
        )
    return noise


def calibrate_noise(
    plant: dict[str, Any],
    scenario: str,
    design_file: str,
    sets: Sequence[tuple[str, ...] | None],
    duration: float | None,
    path: Path,
) -> tuple[Path, list[dict[str, Any]]]:
    """Each sensor set's filter noise fitted to a calibration run; the model with it, at ``path``.

    Per set: the LQG with the assumed noise on the study's scenario, seed
    `CALIBRATION_SEED` (outside the evaluation seeds), then `fit_noise` on its readings,
    inputs and measured forces. The design model is written again with the fits in its
    ``meta["noise"]`` (`with_noise`): ``kalman.noise = "identified"`` reads them.
    """
    from vaisdc_mj.controllers.kalman import SENSORS, KalmanSettings
    from vaisdc_mj.model.design_files import load_design_model, save_design_model
    from vaisdc_mj.studies.designing.noise import CALIBRATION_SEED, fit_noise, with_noise
    from vaisdc_mj.studies.runs.experiment import run_compare

    model = load_design_model(design_file)
    fits = []
    for sensors in sets:
        if sensors is None:
            continue
        (cfg,) = _runs(
            plant,
            scenario,
            (CALIBRATION_SEED,),
            [("calibration", design_file, (sensors,), "assumed")],
            duration,
        )
        _, trajs = run_compare(build_run(cfg), None, figures=False)
        tr = trajs["lqg"]
        base = KalmanSettings(sensors=tuple(sensors))
        y = tr.readings[:, [SENSORS[c] for c in base.sensors]]
        fit = fit_noise(model, tr.dt, base, y, tr.f_measured, tr.u)
        fits.append({**fit, "calibration_completed": bool(tr.completed)})
    source = {
        "plant": plant,
        "scenario": scenario,
        "seed": CALIBRATION_SEED,
        "duration": duration,
        "design": str(design_file),
    }
    return save_design_model(with_noise(model, fits, source), path), fits


def consistency(rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The filter's consistency over the seeds' runs ``rows``: pooled NIS and whiteness.

    Every stable run's innovations (`KalmanFilter.innovation_statistics`) pooled (a run
    that diverged has innovations no noise model explains; the table counts those): the
    NIS mean over all ``N`` samples against its 95% band (chi-square with ``N m`` degrees
    of freedom, over ``N``), and each sensor's lag-1 autocorrelation (the runs' mean,
    weighted by samples) against ``+-1.96 / sqrt(N)``. ``in_band`` when both hold;
    otherwise ``by`` says how far out each is. None when no run logged innovations.
    """
    from scipy.stats import chi2

    stats = [
        r["metrics"]["plant"].get("estimation", {}).get("innovation")
        for r in rows
        if r["status"] == "done" and r["metrics"]["plant"]["stable"]
    ]
    stats = [st for st in stats if st]
    if not stats:
        return None
    n = np.array([st["samples"] for st in stats], dtype=float)
    total, m = float(n.sum()), stats[0]["nis_expected"]
    nis = float(np.sum(n * [st["nis_mean"] for st in stats]) / total)
    band = [float(chi2.ppf(0.025, total * m) / total), float(chi2.ppf(0.975, total * m) / total)]
    lag1 = np.array([st["lag1_autocorrelation"] for st in stats])
    lag1 = (n[:, None] * lag1).sum(axis=0) / total
    white = float(1.96 / np.sqrt(total))
    by = []
    if not band[0] <= nis <= band[1]:
        edge, side = (band[0], "below") if nis < band[0] else (band[1], "above")
        ratio = nis / edge
        by.append(
            f"NIS {abs(ratio - 1):.1%} {side} the band"
            if 0.5 <= ratio <= 2
            else f"NIS {ratio:.3g}x the band's {'bottom' if side == 'below' else 'top'}"
        )
    worst = int(np.argmax(np.abs(lag1)))
    if abs(lag1[worst]) > white:
        by.append(
            f"lag-1 {lag1[worst]:+.3f} on {stats[0]['sensors'][worst]} "
            f"({abs(lag1[worst]) / white:.3g}x the band)"
        )
    return {
        "runs": len(stats),
        "samples": int(total),
        "nis_mean": nis,
        "nis_expected": m,
        "nis_mean_band95": band,
        "lag1_autocorrelation": lag1.tolist(),
        "whiteness_band95": white,
        "in_band": not by,
        "by": "; ".join(by),
        "nis_reference": stats[0].get("nis_reference"),
    }


def _calibration_seed() -> int:
    from vaisdc_mj.studies.designing.noise import CALIBRATION_SEED

    return CALIBRATION_SEED


def _consistency_cell(c: dict[str, Any] | None) -> str:
    if c is None:
        return "n/a"
    lo, hi = c["nis_mean_band95"]
    lag = max(c["lag1_autocorrelation"], key=abs)
    verdict = "in band" if c["in_band"] else f"out: {c['by']}"
    return (
        f"{c['nis_mean']:.3g} [{lo:.3g}, {hi:.3g}] | {lag:+.3f} "
        f"[+-{c['whiteness_band95']:.3f}] | {verdict}"
    )


def sensing_markdown(record: dict[str, Any]) -> str:
    """The estimation gap per design and sensor set, and the smallest set that is enough.

    Long: the table's columns and the sentences that read them, from the same record.
    """
    from vaisdc_mj.sim.stats import iqm_text

    n = len(record["seeds"])
    lines = [
        f"### Estimation gap and sensor selection: {record['scenario']}, {n} seeds, sensor "
        f"noise {record['noise'][0]:g} m (encoder), {record['noise'][1]:g} rad (chord), "
        f"{record['moment_noise']:g} N m (base moment), "
        f"{record['curvature_noise']:g} 1/m (each curvature station)",
        "",
        "| design | sensing | filter noise | IAE IQM [95% CI] | over full state "
        "| J IQM [95% CI] | unstable | NIS mean [95% band] | lag-1 worst [95% band] "
        "| filter consistent |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in record["rows"]:
        cell = f"failed ({r['failed']})" if r["iae"] is None else iqm_text(r["iae"])
        cost = "n/a" if r.get("cost") is None else iqm_text(r["cost"])
        over = r.get("over_full_state")
        ratio = "" if over is None else f"{over:.3f}"
        cons = (
            "| |"
            if r["sensing"].startswith("full")
            else _consistency_cell(r.get("consistency"))
            if r.get("consistency")
            else "n/a | | "
        )
        lines.append(
            f"| {r['design']} | {r['sensing']} | {r.get('noise') or ''} | {cell} | "
            f"{ratio} | {cost} | "
            f"{r['unstable']} of {r['runs']} | {cons} |"
        )
    lines.append("")
    lines.append(
        "- NIS: the filter's normalised innovation squared over every seed's samples, "
        "against the innovation covariance of the filter as run (its steady gains "
        "from the start's covariance); its mean is the number of sensors when the "
        "design model and the noise model are right, inside the band with 95% "
        "probability. Lag-1: each sensor's normalised innovations' autocorrelation "
        "(the worst sensor's), 0 for white innovations. Both over the stable runs."
    )
    for design, fits in sorted(record.get("identified_noise", {}).items()):
        each = "; ".join(f"{', '.join(f['sensors'])}: q {f['q']:.3g}, r {f['r']:.3g}" for f in fits)
        lines.append(
            f"- {design}, identified noise (maximum likelihood of the filter's "
            "innovations on a calibration run, seed "
            f"{_calibration_seed()}; q and r scale the assumed process and sensor "
            f"std): {each}."
        )
    lines.append("")
    if not any(
        "base-moment" in r["sensing"] for r in record["rows"] if r["design"] == "paper-designed"
    ):
        lines.append(
            "- The paper design has no base-moment or curvature rows: its model is "
            "a pinned rigid link, which carries no moment at its base and does not "
            "bend."
        )
    for design, sel in sorted(record["smallest_enough"].items()):
        if sel["full_state_unstable"]:
            what = (
                f"no selection: the full-state reference is unstable in "
                f"{sel['full_state_unstable']} of {n} seeds"
            )
        else:
            what = sel["sensors"] or "none of the sets tried"
        lines.append(
            f"- {design}: the smallest sensor set within {record['within']:.0%} of the "
            f"full state's IAE, stable on every seed: {what}."
        )
    return "\n".join(lines) + "\n"
