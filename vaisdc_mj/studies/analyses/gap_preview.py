"""What preview buys (``gap --close --preview``): the redesigned MPC that sees the force ahead.

The oracle against the clairvoyant bound is the price of not knowing the future
(`vaisdc_mj.studies.analyses.gap_bound`). A controller a user could build pays less of it: the
MPC on the identified design model with ``force_model = "preview"`` (the scenario's
forces over its horizon, as a planned insertion would give them), over horizons from
the held-force MPC's 10 steps to the whole run. Per variant and scenario: each
horizon's IAE and J on the MuJoCo plant beside the redesigned held-force rows, the
oracle's J and, where computed, the plant's bound. Up to `CONDENSED_MAX` steps the
preview MPC solves the condensed QP (DAQP, the MPC's default); beyond, the sparse one
(OSQP): over long horizons the condensed QP of a model with unstable modes (above the
buckling load) is too ill-conditioned (164 failed QPs of 500 at 100 steps on the
clamped N = 10 runout, 132 at 300, where the sparse form fails none). Failed QPs are
counted in the table.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.studies.analyses.gap_bound import group_key

__all__ = ["WHOLE", "parse_horizons", "preview_runs", "preview_rows", "preview_markdown"]

#: The horizon that covers the whole run (its number of control steps).
WHOLE = "whole"
#: The longest horizon solved in the condensed form (steps); longer ones, sparse.
CONDENSED_MAX = 50


def parse_horizons(text: str) -> tuple[int | str, ...]:
    """``--preview``'s comma list: horizons >= 1 (steps) or ``whole``; a one-line error else."""
    out: list[int | str] = []
    for part in text.split(","):
        part = part.strip()
        if part == WHOLE:
            value: int | str = WHOLE
        else:
            try:
                value = int(part)
            except ValueError:
                value = -1
            if isinstance(value, int) and value < 1:
                raise ConfigError(
                    f"--preview {part!r}: expected horizons >= 1 (steps) or "
                    f"{WHOLE!r}, comma-separated"
                )
        if value in out:
            raise ConfigError(f"--preview names {part!r} twice")
        out.append(value)
    return tuple(out)


def _steps(cfg: dict[str, Any]) -> int:
    from vaisdc_mj.sim.scenarios import scenario_from_mapping

    return int(scenario_from_mapping(cfg["scenario"], seed=cfg.get("seed")).n_steps)


def preview_runs(
    closed: Sequence[dict[str, Any]], horizons: Sequence[int | str]
) -> list[dict[str, Any]]:
    """Per variant and scenario of the redesigned runs ``closed``: the preview MPC per horizon."""
    seen: dict[str, dict[str, Any]] = {}
    for c in closed:
        seen.setdefault(group_key(c), c)
    runs = []
    for c in seen.values():
        base = {k: v for k, v in c.items() if k not in ("stability", "controllers")}
        for h in horizons:
            np_ = _steps(c) if h == WHOLE else int(h)
            form = "condensed" if np_ <= CONDENSED_MAX else "sparse"
            mpc = {"horizon": np_, "force_model": "preview", "formulation": form}
            runs.append({**base, "controller": "mpc", "controllers": {"mpc": mpc}})
    return runs


def preview_rows(
    results: Sequence[dict[str, Any]],
    closure: Sequence[dict[str, Any]],
    variant_of: Callable[[dict[str, Any]], dict[str, Any]],
) -> list[dict[str, Any]]:
    """One row per preview run (``results``: its sweep results), beside its variant's closure.

    ``variant_of``: a run config's variant as the closure rows name it (`gap.variant`).

    Each row: the variant, the horizon (steps; ``whole`` named), IAE, J, the failed QPs,
    contact, and the variant's references from ``closure`` (`closure_rows`): the
    redesigned held-force rows' J per controller, the oracle's J, the plant's bound.
    """
    refs: dict[tuple[Any, ...], dict[str, Any]] = {}
    for r in closure:
        if r.get("design") != "identified":
            continue
        key = tuple(sorted(r["variant"].items()))
        ref = refs.setdefault(key, {"held": {}})
        ref["held"][r["controller"]] = {"iae": r["iae_mujoco"], "cost": r["cost_mujoco"]}
        if r.get("oracle"):
            ref["oracle"] = {
                "iae": r["oracle"]["iae"],
                "cost": r["oracle"].get("cost"),
                "contact_kept": r["oracle"].get("contact_kept"),
            }
        if r.get("bound"):
            ref["bound"] = r["bound"]["mujoco"].get("cost")
    rows = []
    for res in results:
        cfg = res["config"]
        variant = variant_of(cfg)
        horizon = cfg["controllers"]["mpc"]["horizon"]
        whole = WHOLE if horizon == _steps(cfg) else str(horizon)
        row: dict[str, Any] = {
            "variant": variant,
            "preview": whole,
            "horizon": horizon,
            "formulation": cfg["controllers"]["mpc"]["formulation"],
        }
        if res["status"] != "done":
            rows.append({**row, "error": res["error"]})
            continue
        m = res["metrics"]["plant"]
        row |= {
            "iae": m["iae"],
            "cost": m["cost"],
            "stable": m["stable"],
            "qp_failures": m.get("qp_failures"),
            "contact_kept": m.get("contact_kept"),
            **refs.get(tuple(sorted(variant.items())), {}),
        }
        rows.append(row)
    return rows


def preview_markdown(rows: Sequence[dict[str, Any]], title: str) -> str:
    """The preview table: per variant and horizon, IAE and J against the references."""

    def num(v: Any, fmt: str = ".4g") -> str:
        return "n/a" if v is None else format(v, fmt)

    lines = [
        f"### What preview buys: {title}",
        "",
        "The redesigned MPC (the identified design model, the paper's weights) seeing the "
        "scenario's forces over its horizon (`force_model = preview`), "
        "against the redesigned rows that hold the measured force, the oracle and the "
        "plant's clairvoyant bound (`--bound`; n/a where not computed). J, the cost "
        "the designs minimise, is the metric the bound bounds.",
        "",
        "| N | base | tissue | horizon (steps) | QP | IAE | J | J redesigned, force held "
        "| J oracle | J bound | failed QPs | contact |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        v = r["variant"]
        h = f"{r['horizon']} (whole run)" if r["preview"] == WHOLE else str(r["horizon"])
        # (a held-force MPC's J where the closure ran one, else its LQR's)
        if "error" in r:
            lines.append(
                f"| {v['segments']} | {v['base']} | {v['tissue']} | {h} | {r['formulation']} | "
                f"failed: {r['error']} | | | | | | |"
            )
            continue
        held = (r.get("held", {}).get("mpc") or r.get("held", {}).get("lqr") or {}).get("cost")
        o = r.get("oracle") or {}
        contact = {True: "kept", False: "lost", None: "n/a"}[r.get("contact_kept")]
        lines.append(
            f"| {v['segments']} | {v['base']} | {v['tissue']} | {h} | {r['formulation']} | "
            f"{num(r['iae'])} | {num(r['cost'])} | {num(held)} | {num(o.get('cost'))} | "
            f"{num(r.get('bound'))} | {r.get('qp_failures') or 0} | {contact} |"
        )
    return "\n".join(lines) + "\n"
