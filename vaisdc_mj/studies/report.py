"""The main job on defaults.

Compares the controllers on both paper scenarios, audits the claims, and writes a
short Markdown report with tables and figures.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from vaisdc_mj.media.figures import FIGURES, plot_comparison
from vaisdc_mj.model.design import DesignModel, ModelSet
from vaisdc_mj.model.design_files import save_design_model
from vaisdc_mj.model.provenance import write_text
from vaisdc_mj.sim.scenarios import get_scenario
from vaisdc_mj.studies.analyses.claims import audit, claims_markdown
from vaisdc_mj.studies.runs.experiment import CompareConfig, run_compare
from vaisdc_mj.studies.vae.defaults import (  # (the main job's VAE settings)
    REPORT_DATASET,
    REPORT_VAE,
)

__all__ = ["REPORT_CONTROLLERS", "make_report", "plant_comparison"]

PLANT_CONTROLLERS = ("pid", "lqr", "mpc")
#: The controllers the gap study redesigns (PID's law does not use a design model).
CLOSE_CONTROLLERS = ("lqr", "mpc")
#: The preview MPC's horizons in the gap stage (steps): the held-force MPC's 10 and 50
#: (1 s), both in the condensed QP; longer ones (`gap --preview 200,whole`) solve the
#: sparse QP, about 2 min more here.
REPORT_PREVIEW = (10, 50)
#: How to get the clairvoyant bound the gap stage leaves out (minutes per variant).
BOUND_COMMAND = (
    "vaisdc-mj gap --scenario runout --controllers lqr,mpc --segments 10 "
    "--base clamped --tissue axial,fixed --close --bound --out results/bound"
)
#: (label, segments) of the MuJoCo variants in the report: N = 1 and a flexible chain.
MUJOCO_VARIANTS = (("mujoco N=1", 1), ("mujoco N=10", 10))

REPORT_CONTROLLERS = ("pid-literal", "pid", "lqr", "lqr-continuous", "mpc", "mpc-literal")
_COLUMNS = (
    ("settling_time", "settling (s)"),
    ("iae", "IAE"),
    ("max_abs_theta", "max abs theta"),
    ("energy", "energy (N^2 s)"),
    ("input_tv", "input TV (N)"),
    ("peak_u", "peak abs u (N)"),
    ("saturated_fraction", "saturated"),
    ("stable", "stable"),
)


def _cell(v: Any) -> str:
    if v is None:
        return "never"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def metrics_table(metrics: dict[str, Any]) -> str:
    """The per-controller metrics of one scenario as Markdown."""
    head = "| controller | " + " | ".join(c for _, c in _COLUMNS) + " |"
    sep = "|---" * (len(_COLUMNS) + 1) + "|"
    rows = [head, sep]
    for name, m in metrics["controllers"].items():
        rows.append(f"| {name} | " + " | ".join(_cell(m.get(k)) for k, _ in _COLUMNS) + " |")
    return "\n".join(rows) + "\n"


def plant_comparison(
    out: Path, *, seed: int | None = None, progress: Callable[[str], None] | None = None
) -> str:
    """Run the controllers on the paper plant and the MuJoCo variants; a Markdown table."""
    from vaisdc_mj.sim.plants.mujoco_model import ChainSettings

    rows = [
        "| scenario | controller | plant | settling (s) | IAE | max abs theta | energy | stable "
        "| contact kept |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in ("linear", "runout"):
        sc = get_scenario(name, seed=seed)
        variants = [("paper", CompareConfig(scenario=sc, controllers=PLANT_CONTROLLERS))]
        for label, n in MUJOCO_VARIANTS:
            cfg = CompareConfig(
                scenario=sc,
                controllers=PLANT_CONTROLLERS,
                plant="mujoco",
                plant_settings=ChainSettings(segments=n),
            )
            variants.append((label, cfg))
        results = {}
        for label, cfg in variants:
            sub = out / name / label.replace(" ", "_").replace("=", "")
            results[label], _ = run_compare(cfg, sub, figures=False, progress=progress)
        for ctrl in PLANT_CONTROLLERS:
            for label, _ in variants:
                m = results[label]["controllers"][ctrl]
                keys = ("settling_time", "iae", "max_abs_theta", "energy", "stable", "contact_kept")
                cells = " | ".join(
                    "n/a" if k == "contact_kept" and m[k] is None else _cell(m[k]) for k in keys
                )
                rows.append(f"| {name} | {ctrl} | {label} | {cells} |")
    return "\n".join(rows) + "\n"


def gap_table(
    out: Path, *, seed: int | None = None, progress: Callable[[str], None] | None = None
) -> str:
    """The gap at N = 10 and its closure, both scenarios, across tissue rungs.

    The axial rung with a clamped and a free base, and the fixed and elastic rungs with a
    clamped one. Through the sweep engine; each variant identified, LQR and MPC redesigned on it.

    Long: both scenarios' gap studies and the transfer matrix, in the report's order.
    """
    import os
    import shutil

    from vaisdc_mj.studies.analyses.gap import (
        base_label,
        close_runs,
        close_study,
        gap_runs,
        variant_label,
    )
    from vaisdc_mj.studies.analyses.transfer import transfer_study

    parts = []
    for name in ("linear", "runout"):
        runs = gap_runs(name, CLOSE_CONTROLLERS, (10,), bases=("clamped", "free"), seed=seed)
        runs += gap_runs(name, CLOSE_CONTROLLERS, (10,), tissues=("fixed", "elastic"), seed=seed)
        sub = out / name
        # A fresh store: a sweep resumes by config hash, but the report must reflect this code
        # (and no model of an earlier run may be picked up beside this one's).
        (sub / "gap.sqlite").unlink(missing_ok=True)
        for stale in ("models", "oracles"):
            shutil.rmtree(sub / stale, ignore_errors=True)
        workers = min(2, os.cpu_count() or 1)
        md, _ = close_study(
            runs,
            sub,
            f"{name}, N = 10, tissue rungs axial, fixed and elastic",
            workers=workers,
            progress=progress,
            preview=REPORT_PREVIEW,
        )
        parts.append(md.read_text())
        if name == "runout":  # the LQR's redesigns on every plant (the closure's models)
            if progress:
                progress("transfer matrix: each plant's LQR redesign on every plant")
            # The clamped variants beside the paper plant (the free base's row and column
            # nearly repeat the paper plant's: docs/findings.md has the full matrix).
            # (the elastic rung's runs start out of contact; its row is the gap table's)
            lqr = [
                c
                for c in runs
                if c["controller"] == "lqr"
                and base_label(c["plant"]) == "clamped"
                and c["plant"].get("tissue") != "elastic"
            ]
            tpath, _ = transfer_study(close_runs(lqr, sub), sub, variant_label, workers=workers)
            parts.append("\n" + tpath.read_text())
        if progress:
            progress(f"gap table {name}")
    return "\n".join(parts) + (
        "\n(A variant names its base when free and its tissue when not axial; axial: the "
        "paper's block, a frictionless face along the axis wherever the base goes; fixed: a "
        "world-fixed block whose friction holds the tip; elastic: an anchored tissue the tip "
        "indents, driven by displacement, so a bent tool feels less than f.)\n\n"
        "The clairvoyant bound on the plant (the least J any input sequence reaches for the "
        "known force, and each row's J split into the design model's part, not knowing the "
        "future and the plant's) costs minutes per variant and is left out here: "
        f"`{BOUND_COMMAND}`.\n"
    )


#: The main job's randomised task: the clamped N = 10 chain of the gap stage, its stiffness,
#: damping and tissue and the force levels drawn per episode around the MJCF's values (EI
#: 0.25 N m^2, damping ratio 0.05, tissue 2000 N/m and 20 N s/m). Friction is left out:
#: on the axial rung a tip with friction loses contact at once (docs/findings.md).
REPORT_RANDOMIZE = {
    "bending_stiffness": ["uniform", 0.2, 0.3],
    "damping_ratio": ["uniform", 0.025, 0.1],
    "tissue_stiffness": ["loguniform", 1000.0, 4000.0],
    "tissue_damping": ["uniform", 10.0, 30.0],
    "force_scale": ["uniform", 0.8, 1.2],
}
#: Episodes per design of the randomised task.
REPORT_RANDOM_EPISODES = 40


def randomized_table(
    design: DesignModel | None,
    *,
    robust: ModelSet | None = None,
    seed: int | None = None,
    progress: Callable[[str], None] | None = None,
    episodes: int = REPORT_RANDOM_EPISODES,
) -> tuple[str, dict[str, Any]]:
    """LQR paper-designed, redesigned (``design``) and robust on the randomised runout task.

    ``robust``: a set of models at the randomisation's vertices (`vertex_set`), for the
    LQR's min-max design; the row is left out without one.

    Returns the Markdown table (return and IAE as IQM with 95% bootstrap intervals, the
    episodes the task ended early, the probability of improvement) and the record.

    Long: three designs evaluated on the same randomised episodes, and their table.
    """
    from vaisdc_mj.sim.stats import probability_of_improvement
    from vaisdc_mj.studies.runs.evaluate import evaluate

    kwargs = {"segments": 10, "randomize": REPORT_RANDOMIZE}
    s = 0 if seed is None else int(seed)
    rows = {}
    designs = (("paper-designed", None), ("redesigned", design), ("robust", robust))
    for label, model in designs:
        if label != "paper-designed" and model is None:
            continue
        if progress:
            progress(f"randomised task: LQR {label}, {episodes} episodes")
        rows[label], _ = evaluate(
            "soft_tool",
            "runout_force",
            "lqr",
            episodes=episodes,
            seed=s,
            task_kwargs=kwargs,
            design=model,
        )
    record: dict[str, Any] = {
        "task": "soft_tool/runout_force",
        "task_kwargs": kwargs,
        "episodes": episodes,
        "seed": s,
        "robust_members": list(robust.labels) if robust else None,
        "designs": rows,
    }
    ret = {k: [e["return"] for e in r["per_episode"]] for k, r in rows.items()}
    for a, b in (("redesigned", "paper-designed"), ("robust", "redesigned")):
        if a in ret and b in ret:
            poi = probability_of_improvement(ret[a], ret[b], seed=s)
            record.setdefault("probability_of_improvement", {})[f"{a} > {b}"] = poi
    return randomized_markdown(record), record


def randomized_markdown(record: dict[str, Any]) -> str:
    """The randomised task's table from its record (`randomized_table`; the docs' block)."""
    from vaisdc_mj.sim.stats import iqm_text

    episodes, rows = record["episodes"], record["designs"]
    spec = ", ".join(
        f"{k} {d[0]} [{d[1]:g}, {d[2]:g}]" for k, d in record["task_kwargs"]["randomize"].items()
    )
    lines = [
        f"`{record['task']}`, N = {record['task_kwargs']['segments']}, clamped base, axial "
        f"tissue, {episodes} episodes (seed {record['seed']}); drawn per episode: {spec}.",
        "",
        "| LQR | return IQM [95% CI] | IAE IQM [95% CI] | IAE median | IAE worst | ended early |",
        "|---|---|---|---|---|---|",
    ]
    members = record.get("robust_members")
    names = {"robust": f"robust (min-max over {', '.join(members)})" if members else ""}
    for label, r in rows.items():
        worst = max(e["metrics"]["iae"] for e in r["per_episode"])
        lines.append(
            f"| {names.get(label) or label} | {iqm_text(r['return'], '.1f')} | "
            f"{iqm_text(r['iae'])} | {r['iae']['median']:.3g} | {worst:.3g} | "
            f"{r['ended_early']} of {episodes} |"
        )
    pois = record.get("probability_of_improvement") or {}
    if pois:
        lines.append("")
    for pair, poi in pois.items():
        a, b = pair.split(" > ")
        c = poi["ci95"]
        lines.append(
            f"P({a} return > {b}) = {poi['value']:.3f}"
            + ("" if c is None else f" [{c[0]:.3f}, {c[1]:.3f}]")
            + "."
        )
    lines += [
        "",
        "(IAE of theta over each episode's completed part: an episode the task ends early, "
        "by collapse or lost contact, keeps the IAE up to its end; the return counts what "
        "it lost. Per-episode draws and metrics: `randomized.json`.)",
    ]
    return "\n".join(lines) + "\n"


def render_clip(
    path: Path,
    report_dir: Path,
    *,
    seed: int | None = None,
    progress: Callable[[str], None] | None = None,
    design: DesignModel | None = None,
    tissue: str = "axial",
) -> str:
    """Render the report's clip: paper-designed against redesigned MPC on the N = 10 chain.

    Runout force, clamped base; a third panel, the redesigned LQG reading the encoder and
    the base moment (its estimate of theta drawn against the true one). Without
    ``design`` (an identified model of that chain), PID, LQR and MPC designed on the
    paper model. ``tissue``: the rung (the elastic one's clip has the two MPCs and an
    inset of the contact, the indentation at true scale). Markdown that links or explains.

    Long: the clip's job, its files and the sentence that links them.
    """
    import os

    from vaisdc_mj.media.render import RenderSettings, VideoJob, render_video, write_preview
    from vaisdc_mj.model.errors import ConfigError
    from vaisdc_mj.model.provenance import write_provenance
    from vaisdc_mj.sim.gl import require_backend
    from vaisdc_mj.sim.plants import plant_settings

    try:
        backend, _ = require_backend()
        if design is not None and tissue == "elastic":
            ctrls, designs = ("mpc", "mpc"), (None, design)
        elif design is not None:
            ctrls, designs = ("mpc", "mpc", "lqg-strain"), (None, design, design)
        else:
            ctrls, designs = tuple(PLANT_CONTROLLERS), ()
        job = VideoJob(
            scenario=get_scenario("runout", seed=seed),
            controllers=ctrls,
            chain=plant_settings("mujoco", {"segments": 10, "tissue": tissue}),
            settings=RenderSettings(width=400, height=300, fps=30.0, duration=6.0),
            designs=designs,
        )
        if progress:
            progress(f"rendering {path} ({backend})")
        _, frames = render_video(job, path)
        write_preview(frames, path.with_suffix(".png"), width=720)
        write_provenance(
            path.with_suffix(".json"), "report", {**job.to_dict(), "backend": backend}, seed
        )
    except ConfigError as e:
        return f"No clip: {e}.\n"
    rel = Path(os.path.relpath(path.resolve(), report_dir.resolve()))
    preview = rel.with_suffix(".png").as_posix()
    what = "PID, LQR, MPC designed on the paper model"
    if design is not None and tissue == "elastic":
        what = (
            "the elastic tissue rung: MPC designed on the paper model against MPC designed on "
            "the model identified on this rung; the inset is the contact at true scale"
        )
    elif design is not None:
        what = (
            "MPC designed on the paper model against MPC designed on the identified model, "
            "and the LQG on the identified model reading only the base encoder and a strain "
            "gauge at the base (its theta estimate the lighter line)"
        )
    return (
        f"Side-by-side clip ({what}; MuJoCo N = 10, clamped base, {tissue} rung, runout, "
        f"6 s, {backend}): "
        f"[{path}]({rel.as_posix()}); preview:\n\n![clip preview]({preview})\n"
    )


def sensing_table(
    design: DesignModel, out: Path, *, progress: Callable[[str], None] | None = None
) -> str:
    """The sensing study (`vaisdc_mj.studies.analyses.sensing`) on the clamped N = 10 chain.

    Paper-designed and redesigned (``design``, read from its file) LQR on the full state
    and LQG on each sensor set, 8 seeded noisy runouts each; the Markdown tables.
    """
    import os

    from vaisdc_mj.studies.analyses.sensing import sensing_study

    if progress:
        progress("sensing: LQR on the full state against LQG per sensor set")
    # Fresh runs: a run's hash names the design file, not its content, which the gap
    # stage has just rewritten.
    (out / "sensing.sqlite").unlink(missing_ok=True)
    path, _ = sensing_study(
        {"kind": "mujoco", "segments": 10},
        out,
        design_file=design.source,
        workers=os.cpu_count() or 1,
        noise=("assumed", "identified"),
    )
    return (
        "LQR on the full design state (x and theta noisy, rates exact) against LQG (the same "
        "LQR behind a Kalman filter) reading only the sensors named, its noise assumed or "
        "identified from a calibration run; `sensing.json` has the intervals' data "
        "(`vaisdc-mj sensing --noise assumed,identified`).\n\n" + path.read_text()
    )


def _clamped_model(models: Sequence[Path], tissue: str = "axial") -> DesignModel | None:
    # The gap study's model of the clamped chain on a rung (the axial one: the clip's plant).
    from vaisdc_mj.model.design_files import load_design_model

    for path in models:
        model = load_design_model(path)
        if model.kind != "identified":
            continue
        plant = model.meta.get("plant", {})
        rung = {"contact": "axial"}.get(plant.get("tissue", "axial"), plant.get("tissue"))
        if (
            rung == tissue
            and plant.get("base", "clamped") == "clamped"
            and plant.get("base_stiffness") is None
        ):
            return model
    return None


def _epoch_progress(name: str, progress: Callable[[str], None] | None):
    """A `train_vae` callback: every 20th epoch, its rate and the time left at most."""
    import time

    if progress is None:
        return None
    start = time.perf_counter()

    def step(e: int, n: int, tr: float, va: float) -> None:
        if e % 20 and e != n:
            return
        el = time.perf_counter() - start
        left = el / e * (n - e)
        progress(
            f"{name} epoch {e}/{n} ({e / el:.2g}/s, at most {left:.0f} s left): "
            f"validation loss {va:.4f}"
        )

    return step


def ensure_dataset(folder: Path, progress: Callable[[str], None] | None = None):
    """The report's VAE dataset in ``folder`` (a `Dataset`): reused when it matches."""
    from dataclasses import asdict

    from vaisdc_mj.model.errors import ConfigError
    from vaisdc_mj.model.provenance import fingerprint
    from vaisdc_mj.studies.vae.dataset import (
        DatasetConfig,
        controller_settings_record,
        load_dataset,
        make_dataset,
    )

    cfg = DatasetConfig(**REPORT_DATASET)
    data_path = folder / "dataset.npz"
    if data_path.is_file():
        try:
            data = load_dataset(data_path)
            same_settings = data.config.get("controller_settings") == controller_settings_record(
                cfg.controller
            )
            # A cache of this environment only: another torch, numpy or MuJoCo remakes it.
            same_env = fingerprint(data.config.get("versions", {})) == fingerprint()
            if data.config["config"] == asdict(cfg) and same_settings and same_env:
                return data
        except ConfigError:
            pass
    if progress:
        progress("making the VAE dataset")
    return load_dataset(make_dataset(cfg, folder))


def checkpoint_path(folder: Path, name: str) -> Path:
    """Where the report keeps its ``name`` ("vae" or "mlp") checkpoint in ``folder``."""
    return folder / f"{name}.ckpt"


def ensure_checkpoint(
    folder: Path, name: str, progress: Callable[[str], None] | None = None
) -> Path:
    """The report's ``name`` ("vae" or "mlp") checkpoint in ``folder``, trained if needed.

    Reused when it matches the dataset (`ensure_dataset`, which must exist), the
    settings and this environment.
    """
    from dataclasses import asdict

    from vaisdc_mj.model.errors import ConfigError
    from vaisdc_mj.model.provenance import fingerprint
    from vaisdc_mj.studies.vae.model import VAEConfig, load_checkpoint, save_checkpoint, train_vae
    from vaisdc_mj.studies.vae.vae_figures import plot_loss

    data = ensure_dataset(folder)
    vcfg = VAEConfig(**REPORT_VAE, **({"model": "mlp"} if name == "mlp" else {}))
    ckpt_path = checkpoint_path(folder, name)
    if ckpt_path.is_file():
        try:
            ck = load_checkpoint(ckpt_path, dataset_hash=data.content_hash)
            if (
                ck["config"] == asdict(vcfg)
                and fingerprint(ck.get("versions", {})) == fingerprint()
            ):
                return ckpt_path
        except ConfigError:
            pass
    if progress:
        progress(f"training the {name.upper()} (at most {vcfg.epochs} epochs)")
    ck = train_vae(data, vcfg, progress=_epoch_progress(name.upper(), progress))
    save_checkpoint(ck, ckpt_path)
    plot_loss(ck["history"], folder / f"{name}.loss.png")
    return ckpt_path


def _background_say(msg: str) -> None:
    import sys

    print(f"[vaisdc-mj] (in the background) {msg}", file=sys.stderr, flush=True)


def _dataset_quietly(folder: Path) -> Path:
    ensure_dataset(folder, _background_say)
    return folder / "dataset.npz"


def _checkpoint_quietly(folder: Path, name: str) -> Path:
    return ensure_checkpoint(folder, name, _background_say)


#: The warm-start comparison's MuJoCo plant in the main job: N = 1, free base.
WARM_START_CHAIN = {"segments": 1, "base": "free"}


def _warm_starts_quietly(folder: Path, seed: int | None) -> dict[str, Any]:
    from vaisdc_mj.sim.plants import plant_settings
    from vaisdc_mj.studies.vae.evaluation import compare_vae

    _background_say("VAE-MPC warm starts on the MuJoCo plant")
    chain = plant_settings("mujoco", WARM_START_CHAIN)
    # A solver table, no verdicts: no timing rounds.
    return compare_vae(
        str(checkpoint_path(folder, "vae")),
        seed=seed,
        mlp=str(checkpoint_path(folder, "mlp")),
        plant="mujoco",
        plant_settings=chain,
        timing_rounds=0,
    )


def start_vae(folder: Path, seed: int | None = None):
    """The VAE's dataset and training, then its warm starts on MuJoCo, in a worker of their own.

    Started now; returns ``(dataset, vae, mlp, warm_starts)`` futures (``.result()``
    waits): the dataset's and the checkpoints' paths, then `compare_vae`'s results on
    the MuJoCo plant (`WARM_START_CHAIN`) with both checkpoints. They are most of the
    main job's time and need none of its other stages, so they run on the second core
    while those run (the MLP had trained in this process at the VAE stage, with the
    second core idle: 46 s of the main job's 272 s; the warm starts ran after the claims
    audit, with the second core idle: 13 s of 283). Training is seeded and
    single-threaded, so the checkpoints are the same bytes as in one process. The
    worker dies with this process (`vaisdc_mj.studies.runs.fanout.die_with_parent`).
    """
    import multiprocessing as mp
    import os
    from concurrent.futures import ProcessPoolExecutor

    from vaisdc_mj.studies.runs.fanout import die_with_parent

    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
    pool = ProcessPoolExecutor(
        max_workers=1, mp_context=ctx, initializer=die_with_parent, initargs=(os.getpid(),)
    )
    # One worker runs them in this order: each starts when the one before has ended.
    jobs = (
        pool.submit(_dataset_quietly, folder),
        pool.submit(_checkpoint_quietly, folder, "vae"),
        pool.submit(_checkpoint_quietly, folder, "mlp"),
        pool.submit(_warm_starts_quietly, folder, seed),
    )
    pool.shutdown(wait=False)  # the worker ends with its four jobs
    return jobs


#: The report's stages, in order: `make_report` announces each as it starts.
STAGES = (
    "paper model, linear force",
    "paper model, runout force",
    "paper plant against the MuJoCo plant",
    "gap study and closure",
    "randomised task",
    "sensing",
    "video",
    "VAE dataset and training",
    "claims audit",
    "VAE-MPC warm starts on the MuJoCo plant",
)


def make_report(
    out: Path,
    *,
    seed: int | None = None,
    progress: Callable[[str], None] | None = None,
    clip: Path | None = Path("renders/report_runout.mp4"),
    vae_dir: Path | None = None,
    stage: Callable[[str], None] | None = None,
) -> Path:
    """Write ``out/report.md`` (and everything it links to); return its path.

    ``stage`` is called with each of `STAGES` as it starts (a progress bar over them;
    a skipped stage is announced with " (skipped)"), ``progress`` with messages.

    Long: the main job's ten stages in the order the report reads, each one call; the
    background jobs are started and joined here.
    """
    stages = iter(STAGES)

    def next_stage(skipped: bool = False) -> None:
        name = next(stages)
        if stage:
            stage(f"{name} (skipped)" if skipped else name)

    out.mkdir(parents=True, exist_ok=True)
    vae_folder = Path("results/vae") if vae_dir is None else vae_dir
    jobs: tuple[Any, ...] = ()
    parts = [
        "# vaisdc-mj report: the paper model\n",
        "Controllers designed on the linearised model, run on the nonlinear paper model "
        "(corrected eq. 9). Scenario presets, model values and controller settings are in "
        "each `metrics.json`. Settling: absolute band 0.01 rad.\n",
    ]
    for name in ("linear", "runout"):
        next_stage()
        cfg = CompareConfig(scenario=get_scenario(name, seed=seed), controllers=REPORT_CONTROLLERS)
        metrics, trajs = run_compare(cfg, out / name, figures=False, progress=progress)
        if not jobs:  # the worker forks with the MPC's kernels compiled, before the figures
            jobs = start_vae(vae_folder, seed)
        plot_comparison(trajs, out / name / "figures", title=cfg.scenario.name, params=cfg.model)
        parts.append(f"\n## Scenario `{name}`\n\n")
        parts.append(metrics_table(metrics))
        parts.append("\n")
        for fig in FIGURES:
            parts.append(f"![{fig}]({name}/figures/{fig}.png)\n")
    data_job, vae_job, mlp_job, warm_job = jobs
    parts.append("\n## Paper plant against the MuJoCo plant\n\n")
    parts.append(
        "The same controllers (designed on the paper model, design values read from the "
        "compiled MJCF) on the MuJoCo soft-tool chain with the tissue in contact: N = 1 and "
        "a flexible N = 10 chain, clamped base (`models/soft_tool/README.md`).\n\n"
    )
    next_stage()
    parts.append(plant_comparison(out / "plants", seed=seed, progress=progress))
    parts.append("\n## Sim-to-model gap and its closure (sweep engine, local pool)\n\n")
    parts.append(
        "Each MuJoCo variant is identified (`vaisdc-mj identify`: a 4-state model per force "
        "from excited data) and LQR and MPC are redesigned on it with the paper's weights; "
        "`gap closed` is `1 - dIAE_redesigned / dIAE_paper_designed` against the paper plant.\n\n"
    )
    next_stage()
    parts.append(gap_table(out / "gap", seed=seed, progress=progress))
    models = sorted((out / "gap" / "runout" / "models").glob("*.json"))
    clamped = _clamped_model(models)
    elastic = _clamped_model(models, "elastic")
    next_stage()
    from vaisdc_mj.model.provenance import write_json

    parts.append(
        "\n## Robustness: a randomised task (domain randomisation, IQM with intervals)\n\n"
    )
    robust = None
    if clamped is not None:  # the set at the drawn stiffness's ends, its robust design
        from vaisdc_mj.studies.designing.robust_study import (
            robust_markdown,
            robust_report,
            vertex_set,
        )

        ei = REPORT_RANDOMIZE["bending_stiffness"]
        robust = vertex_set(clamped, {"bending_stiffness": ei[1:]}, progress)
        save_design_model(robust, out / "robust_set.json")
        if progress:
            progress("robust LQR: one gain per force over the set")
        report = robust_report(robust, clamped.dt)
        write_json(out / "robust.json", report)
    table, record = randomized_table(clamped, robust=robust, seed=seed, progress=progress)
    write_json(out / "randomized.json", record)
    parts.append(table)
    if robust is not None:
        parts.append("\n" + robust_markdown(report))
    next_stage(skipped=clamped is None)
    if clamped is not None:
        parts.append("\n## Sensing: the estimation gap and sensor selection\n\n")
        parts.append(sensing_table(clamped, out / "sensing", progress=progress))
    next_stage(skipped=clip is None)
    if clip is not None:
        parts.append("\n## Video\n\n")
        parts.append(render_clip(clip, out, seed=seed, progress=progress, design=clamped))
        if elastic is not None:
            parts.append("\n")
            parts.append(
                render_clip(
                    clip.with_name(clip.stem.replace("runout", "elastic") + clip.suffix),
                    out,
                    seed=seed,
                    progress=progress,
                    design=elastic,
                    tissue="elastic",
                )
            )
    next_stage()
    vae_data = data_job.result()
    if progress and not mlp_job.done():
        progress("waiting for the VAE's and the MLP's training (in the background)")
    vae_ckpt, mlp_ckpt = vae_job.result(), mlp_job.result()
    next_stage()
    rows = audit(
        out / "claims", seed=seed, progress=progress, vae=vae_ckpt, data=vae_data, mlp=mlp_ckpt
    )
    parts.append("\n## Claims audit\n\n")
    parts.append(claims_markdown(rows))
    held = sum(r["verdict"] == "holds" for r in rows)
    parts.append(f"\n{held} of {len(rows)} claim checks hold. Details: `claims/claims.json`.\n")
    claims_md = (out / "claims" / "claims.md").read_text()
    next_stage(skipped="## VAE-MPC against MPC" not in claims_md)
    if "## VAE-MPC against MPC" in claims_md:
        parts.append("\n" + claims_md[claims_md.index("## VAE-MPC against MPC") :])
        parts.append(f"\nVAE loss curves (Fig. 18): `{vae_ckpt.with_suffix('.loss.png')}`.\n")
        from vaisdc_mj.studies.vae.evaluation import solver_markdown

        if progress and not warm_job.done():
            progress("waiting for the VAE-MPC warm starts on the MuJoCo plant (in the background)")
        res = warm_job.result()
        parts.append(
            "\n"
            + solver_markdown(
                res, "Warm starts on the MuJoCo plant (N = 1, free base, tissue in contact)"
            )
        )
    path = out / "report.md"
    write_text(path, "".join(parts))
    return path
