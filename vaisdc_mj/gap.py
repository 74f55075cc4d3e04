"""Sim-to-model gap studies: each controller on the paper plant and on MuJoCo variants.

Runs go through the sweep engine (`vaisdc_mj.sweep`), locally. The report gives,
per controller and variant, the metrics on both plants and their difference,
the RMS and max difference of theta, and whether the controller still
stabilises; figures show a metric against the swept value per controller, and
theta on both plants overlaid.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from vaisdc_mj.errors import ConfigError
from vaisdc_mj.sweep import build_run, config_hash, read_results, run_sweep

__all__ = ["parse_values", "gap_runs", "gap_study", "gap_markdown"]


def parse_values(text: str | None, cast: Callable[[str], Any], name: str) -> tuple[Any, ...]:
    """Comma-separated values of option ``--name`` (None: the default, one ``None``)."""
    if text is None:
        return (None,)
    try:
        vals = tuple(cast(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ConfigError(f"--{name} {text!r}: expected comma-separated numbers") from None
    if not vals:
        raise ConfigError(f"--{name} {text!r} gives no value")
    return vals


def gap_runs(
    scenario: str,
    controllers: Sequence[str],
    segments: Sequence[int],
    *,
    base_stiffness: Sequence[float | None] = (None,),
    tissue_stiffness: Sequence[float | None] = (None,),
    friction: Sequence[float | None] = (None,),
    tissue: str = "contact",
    seed: int | None = None,
) -> list[dict[str, Any]]:
    """The run configs of a gap study (one per controller and plant variant), each checked."""
    runs = []
    for c, n, kb, kt, mu in itertools.product(
        controllers, segments, base_stiffness, tissue_stiffness, friction
    ):
        plant: dict[str, Any] = {"kind": "mujoco", "segments": int(n), "tissue": tissue}
        if kb is not None:
            plant["base_stiffness"] = float(kb)
        if kt is not None:
            plant["tissue_stiffness"] = float(kt)
        if mu is not None:
            plant["tissue_friction"] = float(mu)
        cfg: dict[str, Any] = {
            "controller": c,
            "plant": plant,
            "scenario": {"preset": scenario},
            "gap": True,
        }
        if seed is not None:
            cfg["seed"] = int(seed)
        build_run(cfg)  # every variant is checked before any run starts
        runs.append(cfg)
    return runs


def _variant(cfg: dict[str, Any]) -> str:
    p = cfg["plant"]
    parts = [f"N={p['segments']}"]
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
                f"| {r['config']['controller']} | {_variant(r['config'])} | failed: {r['error']} |||||||"
            )
            continue
        m, p, g = r["metrics"]["plant"], r["metrics"]["paper"], r["metrics"]["gap"]
        stab = f"{'yes' if g['stable_paper'] else 'no'} / {'yes' if g['stable_plant'] else 'no'}"
        lines.append(
            f"| {r['config']['controller']} | {_variant(r['config'])} | {p['iae']:.4g} | {m['iae']:.4g} | "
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
) -> Path:
    """Run (or resume) the study into ``out/gap.sqlite``; write ``gap.md`` and figures."""
    out.mkdir(parents=True, exist_ok=True)
    db = out / "gap.sqlite"
    run_sweep(runs, db, name="gap", workers=workers, progress=progress)
    by_hash = {r["hash"]: r for r in read_results(db)}
    rows = [by_hash[config_hash(c)] for c in runs]
    (out / "gap.md").write_text(gap_markdown(rows, title))
    _figures(rows, out, title)
    return out / "gap.md"


def _figures(rows: list[dict[str, Any]], out: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [r for r in rows if r["status"] == "done"]
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for c in sorted({r["config"]["controller"] for r in done}):
        pts = sorted((r["config"]["plant"]["segments"], r["metrics"]["gap"]["theta_rms"]) for r in done
                     if r["config"]["controller"] == c)  # fmt: skip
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
