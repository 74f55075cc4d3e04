"""Sim-to-model gap studies: each controller on the paper plant and on MuJoCo variants.

Runs go through the sweep engine (`vaisdc_mj.studies.runs.sweep`), locally. The report gives,
per controller and variant, the metrics on both plants and their difference,
the RMS and max difference of theta, and whether the controller still
stabilises; figures show a metric against the swept value per controller, and
theta on both plants overlaid.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.model.provenance import write_text
from vaisdc_mj.sim.plants.mujoco_model import ChainSettings
from vaisdc_mj.studies.analyses.gap_bound import bound_markdown, cost_split, group_key
from vaisdc_mj.studies.designing.stability import chain as stable_chain
from vaisdc_mj.studies.designing.stability import prepare
from vaisdc_mj.studies.runs.sweep import build_run, config_hash, read_results, run_sweep

__all__ = [
    "parse_values",
    "gap_runs",
    "gap_study",
    "gap_markdown",
    "close_runs",
    "closure_rows",
    "closure_markdown",
    "close_study",
    "oracle_runs",
    "base_label",
    "variant_label",
]


def parse_values(text: str | None, cast: Callable[[str], Any], name: str) -> tuple[Any, ...]:
    """Comma-separated values of option ``--name`` (None: the default, one ``None``)."""
    if text is None:
        return (None,)
    from vaisdc_mj.model.configtools import split_list

    parts = split_list(f"--{name}", text)
    if not parts:
        raise ConfigError(f"--{name} {text!r} gives no value")
    try:
        vals = tuple(cast(v) for v in parts)
    except ValueError:
        raise ConfigError(f"--{name} {text!r}: expected comma-separated numbers") from None
    if len(set(vals)) != len(vals):
        dup = next(v for v in vals if vals.count(v) > 1)
        raise ConfigError(f"--{name} {text!r} gives {dup!r} twice; give distinct values")
    return vals


def gap_runs(
    scenario: str,
    controllers: Sequence[str],
    segments: Sequence[int],
    *,
    plant: str = "mujoco",
    bases: Sequence[str] = ("clamped",),
    base_stiffness: Sequence[float | None] = (None,),
    tissue_stiffness: Sequence[float | None] = (None,),
    friction: Sequence[float | None] = (None,),
    tissues: Sequence[str] = ("axial",),
    seed: int | None = None,
    design_file: str | None = None,
    model: str | None = None,
    duration: float | None = None,
) -> list[dict[str, Any]]:
    """The run configs of a gap study (one per controller and plant variant), each checked.

    With ``design_file`` every controller is designed on that design model (on both
    plants: a model identified on one plant may control another, a robustness study).
    ``model``: a user's own tool MJCF for every variant (`ChainSettings.model`);
    ``duration``: the runs' length (s; None: the scenario preset's).
    """
    runs = []
    for c, n, tissue, base, kb, kt, mu in itertools.product(
        controllers, segments, tissues, bases, base_stiffness, tissue_stiffness, friction
    ):
        table: dict[str, Any] = {
            "kind": plant,
            "segments": int(n),
            "tissue": str(tissue),
            "base": str(base),
        }
        if kb is not None:
            table["base_stiffness"] = float(kb)
        if kt is not None:
            table["tissue_stiffness"] = float(kt)
        if mu is not None:
            table["tissue_friction"] = float(mu)
        if model is not None:
            table["model"] = str(model)
        cfg: dict[str, Any] = {
            "controller": c,
            "plant": table,
            "scenario": {"preset": scenario},
            "gap": True,
        }
        if duration is not None:
            cfg["scenario"]["duration"] = float(duration)
        if seed is not None:
            cfg["seed"] = int(seed)
        if design_file is not None:  # (its kind is the file's: CompareConfig reads it)
            cfg["design"] = {"file": design_file}
        build_run(cfg)  # every variant is checked before any run starts
        runs.append(cfg)
    return runs


def variant_label(cfg: dict[str, Any]) -> str:
    """A run's MuJoCo variant in words: ``N=10``, its rung and base when not the defaults."""
    p = cfg["plant"]
    parts = [f"N={p['segments']}"]
    default = ChainSettings()
    for key in ("tissue", "base"):  # named when not the default (a rung, a free base)
        if p.get(key, getattr(default, key)) != getattr(default, key):
            parts.append(str(p[key]))
    for key, label in (
        ("base_stiffness", "kb"),
        ("tissue_stiffness", "K"),
        ("tissue_friction", "mu"),
    ):
        if key in p:
            parts.append(f"{label}={p[key]:g}")
    return " ".join(parts)


def gap_markdown(rows: list[dict[str, Any]], title: str) -> str:
    """The gap report table (paste-ready Markdown)."""
    lines = [
        f"### Sim-to-model gap: {title}",
        "",
        "| controller | MuJoCo variant | IAE paper | IAE MuJoCo | d IAE | energy paper | energy MuJoCo | "
        "theta RMS diff (rad) | theta max diff (rad) | stable paper / MuJoCo |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r["status"] != "done":
            lines.append(
                f"| {r['config']['controller']} | {variant_label(r['config'])} | failed: {r['error']} |||||||"
            )
            continue
        m, p, g = r["metrics"]["plant"], r["metrics"]["paper"], r["metrics"]["gap"]
        stab = f"{'yes' if g['stable_paper'] else 'no'} / {'yes' if g['stable_plant'] else 'no'}"
        lines.append(
            f"| {r['config']['controller']} | {variant_label(r['config'])} | {p['iae']:.4g} | {m['iae']:.4g} | "
            f"{g['d_iae']:+.3g} | {p['energy']:.4g} | {m['energy']:.4g} | {g['theta_rms']:.3g} | "
            f"{g['theta_max']:.3g} | {stab} |"
        )
    return "\n".join(lines) + "\n"


def gap_study(
    runs: list[dict[str, Any]],
    out: Path,
    title: str,
    *,
    workers: int = 1,
    progress: Callable[[int, int, str], None] | None = None,
    allow_env_change: bool = False,
) -> Path:
    """Run (or resume) the study into ``out/gap.sqlite``; write ``gap.md`` and figures.

    Resuming a database made under another environment raises `EnvironmentChanged`
    unless ``allow_env_change``.
    """
    out.mkdir(parents=True, exist_ok=True)
    db = out / "gap.sqlite"
    run_sweep(
        runs, db, name="gap", workers=workers, progress=progress, allow_env_change=allow_env_change
    )
    by_hash = {r["hash"]: r for r in read_results(db)}
    rows = [by_hash[config_hash(c)] for c in runs]
    from vaisdc_mj.model.provenance import write_table

    write_table(out / "runs", rows)  # every run's config and metrics, flattened
    write_text(out / "gap.md", gap_markdown(rows, title))
    _figures(rows, out, title)
    return out / "gap.md"


def _figures(rows: list[dict[str, Any]], out: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [r for r in rows if r["status"] == "done"]
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for c in sorted({r["config"]["controller"] for r in done}):
        pts = sorted(
            (r["config"]["plant"]["segments"], r["metrics"]["gap"]["theta_rms"])
            for r in done
            if r["config"]["controller"] == c
        )
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=c)
    ax.set(
        xlabel="segments N",
        ylabel="theta RMS difference to the paper plant (rad)",
        title=title,
        xscale="log",
    )
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "gap_vs_segments.png", dpi=110, metadata={"Software": None})
    plt.close(fig)


def base_label(plant: dict[str, Any]) -> str:
    """The base hinge of a run's plant table: ``clamped``, ``free`` or ``k=<value>`` (sprung)."""
    kb = plant.get("base_stiffness")
    return plant.get("base", ChainSettings().base) if kb is None else f"k={kb:g}"


def variant_of(cfg: dict[str, Any]) -> dict[str, Any]:
    """A run's variant as the closure's rows name it: segments, base and tissue."""
    plant = cfg["plant"]
    tissue = plant.get("tissue", ChainSettings().tissue)
    return {"segments": plant["segments"], "base": base_label(plant), "tissue": tissue}


def _variant_key(plant: dict[str, Any]) -> str:
    return config_hash({k: v for k, v in plant.items()})[:12]


#: Identified models of this process, by (plant config hash, identify settings): the
#: identification is seeded and does not depend on the scenario, so the main job's two
#: scenarios identify each plant variant once.
_IDENTIFIED: dict[tuple[str, Any], Any] = {}


def close_runs(
    runs: list[dict[str, Any]],
    out: Path,
    identify_settings: Any = None,
    progress: Callable[[str], None] | None = None,
    order: int | str = 4,
) -> list[dict[str, Any]]:
    """Identify a design model per MuJoCo variant of ``runs``; the redesigned runs.

    Each model is written to ``out/models/<variant>.json`` (its plant config inside);
    each redesigned run is its paper-designed run designed on it. ``order``: 4, the
    structured model (`identify`), or another order of `identify_order` (an ARX model
    of that order, or ``auto``: the holdout's choice, per variant).
    """
    from vaisdc_mj.model.design_files import save_design_model
    from vaisdc_mj.model.provenance import code_revision, versions
    from vaisdc_mj.sim.plants import make_plant, table_settings
    from vaisdc_mj.studies.designing.identify import IdentifySettings, identify, identify_order

    s = identify_settings or IdentifySettings()
    models: dict[str, str] = {}
    kinds: dict[str, str] = {}
    closed = []
    for cfg in runs:
        plant = dict(cfg["plant"])
        key = _variant_key(plant)
        if key not in models:
            settings = table_settings(plant, "mujoco")
            memo = (config_hash(plant), s, str(order))
            if memo not in _IDENTIFIED:
                if progress:  # (the label names a base other than clamped)
                    progress(f"identifying {variant_label(cfg)}")
                meta = {
                    "plant": plant,
                    "plant_hash": config_hash(plant),
                    "seed": s.seed,
                    "versions": versions(),
                    "code": code_revision(),
                }
                make = lambda settings=settings: make_plant("mujoco", settings)  # noqa: E731
                if str(order) == "4":
                    _IDENTIFIED[memo] = identify(make, s, meta)
                else:
                    _IDENTIFIED[memo] = identify_order(make, order, s, meta)[0]
            model = _IDENTIFIED[memo]
            path = out / "models" / f"{key}.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            save_design_model(model, path)
            models[key], kinds[key] = str(path), model.kind
        new = {**cfg, "design": {"kind": kinds[key], "file": models[key]}, "gap": False}
        build_run(new)
        closed.append(new)
    return closed


#: Force nodes of an oracle's full-state model over a scenario's range (plus the buckling
#: load in it): the plant's linearisation is smooth in f, the gains' flip is refined by
#: the Riccati table (`controllers.riccati`).
ORACLE_NODES = 41


def _force_range(cfg: dict[str, Any]) -> tuple[float, float]:
    # The scenario's tissue force over its samples (from 0.05 N: the straight tool's tip
    # position is uncontrollable at f = 0).
    from vaisdc_mj.sim.scenarios import scenario_from_mapping

    sc = scenario_from_mapping(cfg["scenario"], seed=cfg.get("seed"))
    fv = sc.force.values(np.arange(sc.n_steps) * sc.dt)
    lo = max(float(np.min(fv)), 0.05)
    # (a constant force, or a run cut before its first step: a 0.01 N band about it, the
    # grids' routines needing lo < hi)
    return lo, max(float(np.max(fv)), lo + 0.01)


def oracle_runs(runs: list[dict[str, Any]], out: Path) -> list[dict[str, Any]]:
    """The oracle of each run: LQR on the MuJoCo variant's own full linearisation.

    The best a linear design on a perfect model does: the plant's full state seen
    noise-free, the LQR's weights on ``z = C x`` (`FullStateDesignModel`), the gains
    scheduled on the measured force over the scenario's range. One per variant and
    scenario (the same for every controller of it), in ``runs``' order; its model is
    written to ``out/oracles/<variant>-<range>.json``.
    """
    from vaisdc_mj.model.design_files import save_design_model
    from vaisdc_mj.model.provenance import code_revision, versions
    from vaisdc_mj.sim.plants import table_settings
    from vaisdc_mj.studies.designing.linearize import force_grid, full_state_model

    files: dict[tuple[str, float, float], str] = {}
    oracles = []
    for cfg in runs:
        plant = dict(cfg["plant"])
        lo, hi = _force_range(cfg)
        key = (_variant_key(plant), lo, hi)
        if key not in files:
            settings = table_settings(plant, "mujoco")
            chain = stable_chain(settings)
            meta = {
                "plant": plant,
                "plant_hash": config_hash(plant),
                "force_range": [lo, hi],
                "versions": versions(),
                "code": code_revision(),
            }
            model = full_state_model(chain, force_grid(chain, lo, hi, ORACLE_NODES)[0], 0.02, meta)
            path = out / "oracles" / f"{key[0]}-{config_hash([lo, hi])[:8]}.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            save_design_model(model, path)
            files[key] = str(path)
        new = {
            **cfg,
            "controller": "lqr",
            "design": {"kind": "full-state", "file": files[key]},
            "gap": False,
        }
        build_run(new)
        oracles.append(new)
    return oracles


def _stability(row: dict[str, Any]) -> dict[str, Any]:
    # The run's closed loop over its force range, computed where it ran (`close_study`
    # gives every closure run its ``stability`` range: `vaisdc_mj.studies.designing.stability`).
    return row["metrics"]["stability"]


def _remaining(mine: float, oracle: float | None, paper_designed: float) -> float | None:
    # (redesigned - oracle) / (paper-designed - oracle) in one metric (IAE or J); None
    # when the paper-designed run is within 5% of the oracle (no remainder to share out).
    if oracle is None or paper_designed - oracle <= 0.05 * oracle:
        return None
    return (mine - oracle) / (paper_designed - oracle)


def closure_rows(
    paper_rows: list[dict[str, Any]],
    closed_rows: list[dict[str, Any]],
    oracle_rows: list[dict[str, Any]] | None = None,
    bounds: dict[str, dict[str, Any]] | None = None,
) -> list[dict[str, Any]]:
    """``gap.json`` rows: per controller and variant, paper-designed and redesigned.

    ``gap_closed = 1 - dIAE_redesigned / dIAE_paper_designed``, with ``dIAE`` the
    MuJoCo IAE minus the paper-designed controller's IAE on the paper plant (the
    performance the design model promises), same scenario and seed; None where the
    paper-designed gap is within 5% of that IAE (nothing to close). With
    ``oracle_rows`` (`oracle_runs`, one per row) each row carries the oracle's IAE,
    settling time and closed loop, and the redesigned row ``remaining_against_oracle
    = (IAE_redesigned - IAE_oracle) / (IAE_paper-designed - IAE_oracle)``: the share of
    what a perfect model removes that the identified model leaves. With ``bounds``
    (`vaisdc_mj.studies.analyses.gap_bound.variant_bounds`) each row carries its variant's
    ``bound``, its ``cost_split`` in three parts and ``above_bound`` (its J at or above
    the plant's bound, as it must be).

    Long: one row per controller and variant, reading the paper-designed run, the redesigned
    run and the oracle's together.
    """
    out = []
    oracle_rows = oracle_rows or [None] * len(paper_rows)
    oracles: dict[str, dict[str, Any] | None] = {}  # (one oracle serves every controller's row)
    for pr, cr, orow in zip(paper_rows, closed_rows, oracle_rows, strict=True):
        cfg = pr["config"]
        variant = variant_of(cfg)
        if pr["status"] != "done" or cr["status"] != "done":
            out.append(
                {
                    "controller": cfg["controller"],
                    "variant": variant,
                    "error": pr["error"] or cr["error"],
                }
            )
            continue
        ref = pr["metrics"]["paper"]["iae"]
        d_pd = pr["metrics"]["plant"]["iae"] - ref
        key = "" if orow is None else orow["hash"]
        if key not in oracles:
            oracles[key] = _oracle(orow)
        oracle = oracles[key]
        iae_or = None if oracle is None else oracle["iae"]
        cost_or = None if oracle is None else oracle.get("cost")
        for design, row in (("paper", pr), ("identified", cr)):
            m = row["metrics"]["plant"]
            d = m["iae"] - ref
            out.append(
                {
                    "controller": cfg["controller"],
                    "variant": variant,
                    "design": design,
                    "iae_paper_plant": ref,
                    "iae_mujoco": m["iae"],
                    "energy_mujoco": m["energy"],
                    # J, the cost the LQR and the MPC minimise (the paper's weights): the metric
                    # the oracle is optimal in (for its linear model), beside the IAE.
                    "cost_paper_plant": pr["metrics"]["paper"]["cost"],
                    "cost_mujoco": m["cost"],
                    "settling_paper_plant": pr["metrics"]["paper"]["settling_time"],
                    "settling_mujoco": m["settling_time"],
                    "contact_fraction": m.get("contact_fraction"),
                    "contact_kept": m.get("contact_kept"),
                    # The force the tool felt against the scenario's f (rms, N).
                    "felt_force_rms_error": m.get("felt_force_rms_error"),
                    "stable": m["stable"],
                    # No gap to close (within 5% of the promised IAE): no fraction either.
                    "gap_closed": None
                    if design == "paper" or abs(d_pd) <= 0.05 * ref
                    else 1.0 - d / d_pd,
                    "oracle": oracle,
                    "remaining_against_oracle": None
                    if design == "paper"
                    else _remaining(m["iae"], iae_or, pr["metrics"]["plant"]["iae"]),
                    "remaining_against_oracle_cost": None
                    if design == "paper"
                    else _remaining(m["cost"], cost_or, pr["metrics"]["plant"]["cost"]),
                    **_stability(row),
                }
            )
            if bounds is not None:
                _with_bound(out[-1], bounds[group_key(cfg)])
    return out


def _with_bound(r: dict[str, Any], bound: dict[str, Any]) -> None:
    # The row's bound, its three-part split, and whether its J respects the bound.
    r["bound"] = bound
    r["cost_split"] = cost_split(r, bound)
    jb = bound["mujoco"].get("cost")
    r["above_bound"] = None if jb is None or r["cost_mujoco"] is None else r["cost_mujoco"] >= jb


def _oracle(row: dict[str, Any] | None) -> dict[str, Any] | None:
    # The oracle's run (`oracle_runs`): its metrics and its closed loop over the grid.
    if row is None:
        return None
    if row["status"] != "done":
        return {"error": row["error"], "iae": None}
    m = row["metrics"]["plant"]
    return {
        "iae": m["iae"],
        "cost": m["cost"],
        "settling_time": m["settling_time"],
        "stable": m["stable"],
        "energy": m["energy"],
        "contact_kept": m.get("contact_kept"),
        "contact_fraction": m.get("contact_fraction"),
        "felt_force_rms_error": m.get("felt_force_rms_error"),
        "design_file": row["config"]["design"]["file"],
        **_stability(row),
    }


def _stability_cell(r: dict[str, Any]) -> str:
    # The linear loop over the grid: where unstable, where marginal (radius 1 at a mode no
    # input reaches: `vaisdc_mj.studies.designing.linearize.loop_status`), else stable.
    g = r["stability_grid"]
    if r["closed_loop_spectral_radius"] is None:
        return "n/a"
    parts = []
    for name, what in (("unstable", "unstable"), ("marginal", "marginal, a mode no input reaches")):
        u = r.get(f"{name}_forces") or {"count": 0}
        if u["count"]:
            parts.append(f"{what}: {u['lo']:.4g}-{u['hi']:.4g} N ({u['count']} of {g['forces']})")
    return "; ".join(parts) or f"stable at all {g['forces']}"


def closure_markdown(rows: list[dict[str, Any]], title: str) -> str:
    """The closure table: paper-designed against redesigned, per controller and variant."""

    def num(v, fmt):
        return "n/a" if v is None else format(v, fmt)

    lines = [
        f"### Closing the gap: {title}",
        "",
        "| controller | N | base | tissue | design | IAE paper plant | IAE MuJoCo | settling paper plant / MuJoCo (s) | gap closed | IAE oracle | remaining against the oracle | J paper plant | J MuJoCo | J oracle | remaining against the oracle, J | contact | felt - f rms (N) | stable | max closed-loop \\|eig\\| over f | linear loop over f |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        v = r["variant"]
        if "error" in r:
            lines.append(
                f"| {r['controller']} | {v['segments']} | {v['base']} | {v['tissue']} | "
                f"failed: {r['error']} |" + " |" * 15  # (the header's 20 cells)
            )
            continue
        contact = (
            "n/a"
            if r["contact_kept"] is None
            else ("kept" if r["contact_kept"] else f"{r['contact_fraction']:.0%}")
        )
        closed = (
            f"{r['gap_closed']:.1%}"
            if r["gap_closed"] is not None
            else ("" if r["design"] == "paper" else "no gap")
        )
        o = r.get("oracle") or {}
        rem = r.get("remaining_against_oracle")
        rem_cell = "" if r["design"] == "paper" else num(rem, ".1%")
        rem_j = r.get("remaining_against_oracle_cost")
        rem_j_cell = "" if r["design"] == "paper" else num(rem_j, ".1%")
        costs = (
            f"{num(r.get('cost_paper_plant'), '.4g')} | {num(r.get('cost_mujoco'), '.4g')} | "
            f"{num(o.get('cost'), '.4g')} | {rem_j_cell}"
        )
        settle = (
            f"{num(r.get('settling_paper_plant'), '.3g')} / {num(r.get('settling_mujoco'), '.3g')}"
        )
        lines.append(
            f"| {r['controller']} | {v['segments']} | {v['base']} | {v['tissue']} | {r['design']} | "
            f"{r['iae_paper_plant']:.4g} | "
            f"{r['iae_mujoco']:.4g} | {settle} | {closed} | {num(o.get('iae'), '.4g')} | {rem_cell} | "
            f"{costs} | {contact} | {num(r.get('felt_force_rms_error'), '.3g')} | "
            f"{'yes' if r['stable'] else 'no'} | "
            f"{num(r['closed_loop_spectral_radius'], '.4f')} | {_stability_cell(r)} |"
        )
    lines += _shares(rows)
    lines += bound_markdown(rows)
    return "\n".join(lines) + "\n"


def _shares(rows: list[dict[str, Any]]) -> list[str]:
    # Per redesigned row: how much of what is left against the paper plant is the model
    # (redesigned minus oracle) and how much the plant (oracle minus paper plant), in IAE
    # and in J; none against an oracle that lost contact (its run is not a bound).
    out = []
    for r in rows:
        o = r.get("oracle") or {}
        if "error" in r or r["design"] != "identified" or o.get("iae") is None:
            continue
        v = r["variant"]
        what = f"{r['controller']}, N = {v['segments']} {v['base']} {v['tissue']}"
        if o.get("contact_kept") is False:
            frac = o.get("contact_fraction")
            out.append(
                f"- {what}: the oracle loses contact (the tip on the tissue at "
                f"{'n/a' if frac is None else format(frac, '.0%')} of the samples), so its "
                "run bounds nothing here: no split."
            )
            continue
        out.append(f"- {what}: " + "; ".join(_split(r, o)) + ".")
    if not out:
        return []
    return [
        "",
        "The oracle: LQR with the same weights on the plant's own full linearisation "
        "(every joint's position and velocity, seen noise-free), scheduled on the measured "
        "force. It minimises J (the cost in the table, the paper's weights) for that linear "
        "model with the full state and each force held constant; it bounds neither the IAE "
        "nor J on the nonlinear plant under force steps it does not know, so a redesigned "
        "row may beat it. What is left of each redesigned row against the paper plant:",
        "",
        *out,
    ]


def _split(r: dict[str, Any], o: dict[str, Any]) -> list[str]:
    # The two shares of one redesigned row's remainder, in IAE and in J.
    parts = []
    for name, ref, mine, orc in (
        ("IAE", r["iae_paper_plant"], r["iae_mujoco"], o["iae"]),
        ("J", r.get("cost_paper_plant"), r.get("cost_mujoco"), o.get("cost")),
    ):
        if None in (ref, mine, orc):
            continue
        left = mine - ref
        if left <= 0:
            parts.append(f"{name} {mine:.4g}, at or below the paper plant's {ref:.4g}")
            continue
        model, plant = mine - orc, orc - ref
        parts.append(
            f"{name} {mine:.4g} against the paper plant's {ref:.4g} and the oracle's "
            f"{orc:.4g}: {model:+.4g} ({model / left:.0%}) the design model's, {plant:+.4g} "
            f"({plant / left:.0%}) the plant's"
        )
    return parts


def close_study(
    runs: list[dict[str, Any]],
    out: Path,
    title: str,
    *,
    workers: int = 1,
    identify_settings: Any = None,
    progress: Callable[[str], None] | None = None,
    step: Callable[[int, int, str], None] | None = None,
    allow_env_change: bool = False,
    transfer: bool = False,
    order: int | str = 4,
    bound: bool = False,
    preview: Sequence[int | str] = (),
) -> tuple[Path, list[dict[str, Any]]]:
    """The gap study plus its closure: identify, redesign, rerun; ``gap.json`` and ``gap.md``.

    With ``preview`` (horizons) also the redesigned MPC that sees the force ahead, per
    variant and scenario (`vaisdc_mj.studies.analyses.gap_preview`): ``gap_preview.json``.

    With ``bound`` also each variant's clairvoyant bound on the plant and on the paper
    plant (`vaisdc_mj.studies.analyses.gap_bound`; minutes per variant and scenario, cached in
    ``gap.sqlite``) and every row's J split in three parts.

    With ``transfer`` also the transfer matrix (`vaisdc_mj.studies.analyses.transfer`): every
    plant's redesign on every plant over seeded scenarios (``transfer.json``).

    Long: the study's stages (identify, redesign, rerun, oracle, preview, bound) in their
    order, each a call; they share the store and the progress line.
    """
    if transfer:  # refused before any run: it needs two variants or more
        from vaisdc_mj.studies.analyses.transfer import check_transfer

        check_transfer(runs, variant_label)
    from vaisdc_mj.model.provenance import write_json
    from vaisdc_mj.sim.plants import table_settings

    # Every run's closed loop over its scenario's forces, computed where it runs (the
    # grids built here first, for the sweep's forked workers to inherit).
    runs = [{**c, "stability": list(_force_range(c))} for c in runs]
    for plant, band in {
        (config_hash(c["plant"]), tuple(c["stability"])): (c["plant"], c["stability"]) for c in runs
    }.values():
        prepare(table_settings(plant, "mujoco"), *band)
    md = gap_study(
        runs, out, title, workers=workers, progress=step, allow_env_change=allow_env_change
    )
    closed = close_runs(runs, out, identify_settings, progress, order)
    if progress:
        progress("the oracles: LQR on each variant's full linearisation")
    oracles = oracle_runs(runs, out)
    unique = list({config_hash(c): c for c in oracles}.values())  # (one per variant and scenario)
    db = out / "gap.sqlite"
    run_sweep(
        closed + unique,
        db,
        name="gap-closed",
        workers=workers,
        progress=step,
        allow_env_change=allow_env_change,
    )
    by_hash = {r["hash"]: r for r in read_results(db)}
    bounds = None
    if bound:
        from vaisdc_mj.studies.analyses.gap_bound import variant_bounds

        if progress:
            progress("the clairvoyant bounds: iLQR on each variant's plant and the paper plant")
        bounds = variant_bounds(runs, closed, oracles, db, progress=progress)
    rows = closure_rows(
        [by_hash[config_hash(c)] for c in runs],
        [by_hash[config_hash(c)] for c in closed],
        [by_hash[config_hash(c)] for c in oracles],
        bounds,
    )
    write_json(out / "gap.json", rows)
    from vaisdc_mj.model.provenance import write_table

    write_table(out / "gap", rows)
    with md.open("a") as fh:
        fh.write("\n" + closure_markdown(rows, title))
    if preview:
        from vaisdc_mj.studies.analyses.gap_preview import (
            preview_markdown,
            preview_rows,
            preview_runs,
        )

        if progress:
            progress("what preview buys: the redesigned MPC seeing the force ahead")
        pruns = preview_runs(closed, preview)
        run_sweep(
            pruns,
            db,
            name="gap-preview",
            workers=workers,
            progress=step,
            allow_env_change=allow_env_change,
        )
        by_hash = {r["hash"]: r for r in read_results(db)}
        prows = preview_rows([by_hash[config_hash(c)] for c in pruns], rows, variant_of)
        write_json(out / "gap_preview.json", prows)
        with md.open("a") as fh:
            fh.write("\n" + preview_markdown(prows, title))
    if transfer:
        from vaisdc_mj.studies.analyses.transfer import transfer_study

        if progress:
            progress("the transfer matrix: each plant's redesign on every plant")
        designs = [{k: v for k, v in c.items() if k != "stability"} for c in closed]
        tmd, _ = transfer_study(
            designs,
            out,
            variant_label,
            workers=workers,
            step=step,
            allow_env_change=allow_env_change,
        )
        with md.open("a") as fh:
            fh.write("\n" + tmd.read_text())
    return md, rows


@dataclass(frozen=True)
class GapRequest:
    """One ``gap`` study, decoded and checked: its runs and what to do with them.

    Attributes:
        runs: The run configs (`gap_runs`), every one checked.
        title: The tables' title.
        close: Also identify, redesign and rerun (`close_study`).
        transfer: With ``close``, each redesign on every plant.
        order: The redesign's model order (``"4"``, ``"auto"``, ...).
        bound: With ``close``, each variant's clairvoyant bound and the three-part split.
        preview: With ``close``, the preview MPC's horizons (`gap_preview`; empty: none).
    """

    runs: list[dict[str, Any]]
    title: str
    close: bool = False
    transfer: bool = False
    order: str = "4"
    bound: bool = False
    preview: tuple[int | str, ...] = ()

    def config(self) -> dict[str, Any]:
        """What provenance records of the request."""
        return {
            "runs": self.runs,
            "close": self.close,
            "transfer": self.transfer,
            "bound": self.bound,
            "preview": list(self.preview),
            "order": str(self.order),
        }


def gap_request(
    scenario: str,
    controllers: str,
    segments: str,
    *,
    plant: str = "mujoco",
    tissue: str = "axial",
    base: str | None = None,
    stiffness: str | None = None,
    tissue_stiffness: str | None = None,
    friction: str | None = None,
    design_file: str | None = None,
    close: bool = False,
    transfer: bool = False,
    order: str = "4",
    seed: int | None = None,
    model: str | None = None,
    duration: float | None = None,
    bound: bool = False,
    preview: str | None = None,
) -> GapRequest:
    """The command line's ``gap`` options (comma lists as given) as a checked `GapRequest`.

    Every combination the study cannot run is a one-line `ConfigError` here, before
    any write.

    Long: every command-line option parsed and checked before anything runs, in the order of
    the options.
    """
    from vaisdc_mj.model.configtools import split_choices
    from vaisdc_mj.model.vocabulary import BASES, TISSUE_MODES
    from vaisdc_mj.sim.plants import require_capability
    from vaisdc_mj.sim.scenarios import get_scenario
    from vaisdc_mj.studies.runs.experiment import parse_controllers

    get_scenario(scenario)
    require_capability(plant, "chain", "gap")
    tissues = split_choices("--tissue", tissue, (*TISSUE_MODES, "contact"))
    bases = ("clamped",) if base is None else split_choices("--base", base, BASES)
    names = parse_controllers(controllers)
    if stiffness is not None and "free" in bases:
        raise ConfigError("--stiffness springs a clamped base; give it without --base free")
    if design_file is not None and close:
        raise ConfigError("--design-model and --close both set the design model; give one")
    if transfer and not close:
        raise ConfigError("--transfer tests the closure's redesigns on every plant; add --close")
    if bound and not close:
        raise ConfigError(
            "--bound splits the closure's rows against the plant's bound; add --close"
        )
    horizons: tuple[int | str, ...] = ()
    if preview is not None:
        from vaisdc_mj.studies.analyses.gap_preview import parse_horizons

        if not close:
            raise ConfigError("--preview runs the closure's redesigned MPC; add --close")
        horizons = parse_horizons(preview)
    if order != "4":
        from vaisdc_mj.studies.designing.identify import IdentifySettings, check_order

        if not close:
            raise ConfigError(f"--order {order!r} sets the closure's design model; add --close")
        check_order(order, IdentifySettings())
        others = [c for c in names if c != "lqr"]
        if others:
            raise ConfigError(
                f"--order {order!r}: only lqr designs on a model of another order than 4; "
                f"drop {', '.join(others)} from --controllers"
            )
    runs = gap_runs(
        scenario,
        names,
        parse_values(segments, int, "segments"),
        design_file=design_file,
        plant=plant,
        bases=bases,
        base_stiffness=parse_values(stiffness, float, "stiffness"),
        tissue_stiffness=parse_values(tissue_stiffness, float, "tissue-stiffness"),
        friction=parse_values(friction, float, "friction"),
        tissues=tissues,
        seed=seed,
        model=model,
        duration=duration,
    )
    if transfer:
        from vaisdc_mj.studies.analyses.transfer import check_transfer

        check_transfer(runs, variant_label)
    title = f"{scenario}, {', '.join(tissues)}"
    return GapRequest(runs, title, close, transfer, order, bound, horizons)


def run_gap(
    req: GapRequest,
    out: Path,
    *,
    workers: int = 1,
    progress: Callable[[str], None] | None = None,
    step: Callable[[int, int, str], None] | None = None,
    allow_env_change: bool = False,
) -> Path:
    """Run ``req`` into ``out`` (`gap_study`, or `close_study` with ``close``); ``gap.md``."""
    if req.close:
        path, _ = close_study(
            req.runs,
            out,
            req.title,
            workers=workers,
            progress=progress,
            step=step,
            allow_env_change=allow_env_change,
            transfer=req.transfer,
            order=req.order,
            bound=req.bound,
            preview=req.preview,
        )
        return path
    return gap_study(
        req.runs, out, req.title, workers=workers, progress=step, allow_env_change=allow_env_change
    )
