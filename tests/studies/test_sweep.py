"""Sweeps and gap studies: resumable, identical locally and on Dask, honest gaps."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vaisdc_mj.cli import main
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.studies.runs.sweep import (
    config_hash,
    expand,
    load_sweep,
    read_results,
    run_one,
    run_sweep,
)

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _spec(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return load_sweep(p)


SMALL = """
[sweep]
mode = "grid"
[base]
controller = "lqr"
plant.kind = "mujoco"
plant.tissue = "ideal"
scenario.duration = 1.0
[grid]
controller = ["pid", "lqr"]
"plant.segments" = [1, 3]
"scenario.preset" = ["linear", "runout"]
"""


def test_examples_expand():
    assert len(expand(load_sweep(EXAMPLES / "small_sweep.toml"))) == 36
    assert len(expand(load_sweep(EXAMPLES / "gap_study.toml"))) == 12


def test_local_pool_and_dask_give_identical_metrics(tmp_path):
    from distributed import LocalCluster

    runs = expand(_spec(tmp_path, SMALL))
    run_sweep(runs, tmp_path / "local.sqlite", workers=2)
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        run_sweep(runs, tmp_path / "dask.sqlite", scheduler=cluster.scheduler_address)
    a = {r["hash"]: r for r in read_results(tmp_path / "local.sqlite")}
    b = {r["hash"]: r for r in read_results(tmp_path / "dask.sqlite")}
    assert set(a) == set(b) == {config_hash(c) for c in runs}
    for h in a:
        assert a[h]["status"] == b[h]["status"] == "done"
        assert a[h]["metrics"] == b[h]["metrics"]


def test_batched_sweep_equals_one_run_at_a_time(tmp_path):
    from vaisdc_mj.studies.runs.sweep import batch_key

    text = SMALL + '"plant.tissue" = ["ideal", "contact"]\n'
    runs = expand(_spec(tmp_path, text))
    assert len({batch_key(c) for c in runs}) == 4  # segments x tissue: 4 runs share each chain
    run_sweep(runs, tmp_path / "one.sqlite", batch=False)
    run_sweep(runs, tmp_path / "batch.sqlite", workers=2)
    a = {r["hash"]: r for r in read_results(tmp_path / "one.sqlite")}
    b = {r["hash"]: r for r in read_results(tmp_path / "batch.sqlite")}
    assert set(a) == set(b) and len(a) == 16
    for h in a:
        assert a[h]["status"] == b[h]["status"] == "done"
        assert a[h]["metrics"] == b[h]["metrics"]


def test_killed_sweep_resumes_without_repeats(tmp_path):
    cfg = tmp_path / "s.toml"
    cfg.write_text(SMALL.replace("[1, 3]", "[1, 2, 3]"))
    db = tmp_path / "r.sqlite"
    cmd = [sys.executable, "-m", "vaisdc_mj", "sweep", str(cfg), "--db", str(db), "--workers", "1"]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    deadline = time.time() + 120

    def rows_so_far() -> int:
        try:
            return len(read_results(db))
        except ConfigError:  # the file exists a moment before its table
            return 0

    while time.time() < deadline:
        time.sleep(0.3)
        if db.exists() and 2 <= rows_so_far() < 12:
            break
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = len(read_results(db))
    assert 0 < partial < 12
    assert main(["sweep", str(cfg), "--db", str(db), "--workers", "1"]) == 0
    rows = read_results(db)
    assert len(rows) == 12 and len({r["hash"] for r in rows}) == 12
    assert all(r["status"] == "done" for r in rows)


def test_failed_run_is_recorded_and_the_sweep_goes_on(tmp_path):
    runs = expand(_spec(tmp_path, SMALL))[:2]
    bad = {
        **runs[0],
        "scenario": {"preset": "linear", "duration": 1.0, "initial_state": [0.0, 1.5, 0.0, 0.0]},
    }
    # theta0 = 1.5 rad is valid, the run itself then fails? No: make it fail inside the plant.
    bad["plant"] = {
        **bad["plant"],
        "timestep": 0.003,
    }  # control period not a multiple: fails in the run
    counts = run_sweep([bad, *runs], tmp_path / "f.sqlite")
    assert counts["failed"] == 1 and counts["done"] == 2
    rows = {r["hash"]: r for r in read_results(tmp_path / "f.sqlite")}
    assert "not an integer multiple" in rows[config_hash(bad)]["error"]


@pytest.mark.parametrize(
    "text, word",
    [
        (
            '[base]\ncontroller = "lqr"\nplant.kind = "mujoco"\n[grid]\n"plant.wings" = [1]\n',
            "unknown setting plant.wings",
        ),
        (
            '[base]\ncontroller = "lqr"\nplant.kind = "mujoco"\n[grid]\n"plant.segments" = ["five"]\n',
            "wrong type",
        ),
        ('[base]\ncontroller = "lqr"\nplant.kind = "mujoco"\n[grid]\n', "empty grid"),
        (
            '[base]\ncontroller = "lqr"\nplant.kind = "mujoco"\n[grid]\n"plant.segments" = []\n',
            "non-empty list",
        ),
        (
            '[base]\ncontroller = "lqr"\nplant.kind = "mujoco"\n[grid]\n"solver.x" = [1]\n',
            "unknown sweep field",
        ),
        ('[sweep]\nmode = "lattice"\n', "sweep.mode"),
        ('[base]\ncontroller = "lqx"\n[grid]\nseed = [1]\n', "unknown controller"),
    ],
)
def test_bad_sweep_configs_fail_before_any_run(tmp_path, capsys, text, word):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    db = tmp_path / "bad.sqlite"
    assert main(["sweep", str(cfg), "--db", str(db)]) == 2
    err = [x for x in capsys.readouterr().err.splitlines() if not x.startswith("[vaisdc-mj]")]
    assert len(err) == 1 and word in err[0], err
    assert not db.exists()


def test_unreachable_scheduler(tmp_path, capsys):
    cfg = tmp_path / "s.toml"
    cfg.write_text(SMALL)
    assert (
        main(["sweep", str(cfg), "--db", str(tmp_path / "x.sqlite"), "--scheduler", "127.0.0.1:9"])
        == 2
    )
    assert "unreachable" in capsys.readouterr().err


def test_gap_of_the_paper_like_chain_is_below_tolerance():
    # RK4: the model is compared, not the integrator (the default implicitfast's first-order
    # error alone is 1.4e-3 rad here).
    cfg = {
        "controller": "mpc",
        "gap": True,
        "plant": {
            "kind": "mujoco",
            "segments": 1,
            "tissue": "ideal",
            "base": "free",
            "tool_mass": 1e-7,
            "integrator": "RK4",
        },
        "scenario": {"preset": "runout", "duration": 3.0},
    }
    res = run_one(cfg)
    assert res["status"] == "done"
    assert res["metrics"]["gap"]["theta_max"] < 1e-3


def test_stiffer_inner_hinges_give_a_smaller_gap():
    def gap(scale):
        cfg = {
            "controller": "lqr",
            "gap": True,
            "plant": {
                "kind": "mujoco",
                "segments": 5,
                "tissue": "ideal",
                "base": "free",
                "tool_mass": 0.02,
                "inner_stiffness_scale": scale,
            },
            "scenario": {"preset": "runout", "duration": 3.0},
        }
        res = run_one(cfg)
        assert res["status"] == "done", res["error"]
        return res["metrics"]["gap"]["theta_rms"]

    soft, stiff = gap(0.3), gap(100.0)
    assert stiff < soft


def test_gap_cli_and_sweep_report(tmp_path, capsys):
    out = tmp_path / "gap"
    args = [
        "gap",
        "--scenario",
        "linear",
        "--controllers",
        "lqr",
        "--segments",
        "1,3",
        "--tissue",
        "ideal",
        "--workers",
        "1",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    text = (out / "gap.md").read_text()
    assert "| lqr | N=1 ideal |" in text and "| lqr | N=3 ideal |" in text  # the rung named
    assert (out / "gap_vs_segments.png").stat().st_size > 1000
    assert (
        main(["sweep-report", "--db", str(out / "gap.sqlite"), "--out", str(tmp_path / "rep")]) == 0
    )
    header = (tmp_path / "rep" / "runs.csv").read_text().splitlines()[0]
    assert "cfg.plant.segments" in header and "m.gap.theta_rms" in header
    import pyarrow.parquet as pq

    assert pq.read_table(tmp_path / "rep" / "runs.parquet").num_rows == 2


def test_a_runs_stability_is_its_closed_loop_on_the_linearised_plant():
    # `stability = [lo, hi]` in a run: the closed loop's largest eigenvalue magnitude over
    # the force grid, computed where the run ran; checked here at single forces of the
    # grid with the linearisation and the gain built afresh.
    from vaisdc_mj.studies.designing.linearize import (
        closed_loop_radius,
        controller_gain,
        linearize_plant,
    )
    from vaisdc_mj.studies.designing.stability import STABILITY_GRID
    from vaisdc_mj.studies.runs.experiment import config_controller
    from vaisdc_mj.studies.runs.sweep import build_run

    cfg = {
        "controller": "lqr",
        "plant": {"kind": "mujoco", "segments": 3, "base": "clamped"},
        "scenario": {"preset": "linear", "duration": 0.2},
        "stability": [1.0, 4.0],
    }
    rec = run_one(cfg)
    assert rec["status"] == "done", rec["error"]
    st = rec["metrics"]["stability"]
    assert st["stability_grid"] == {"lo": 1.0, "hi": 4.0, "forces": STABILITY_GRID + 1}
    compare = build_run(cfg)
    from vaisdc_mj.sim.plants import make_plant

    plant = make_plant("mujoco", compare.plant_settings)
    ctrl = config_controller(compare, "lqr", plant)
    radii = [
        closed_loop_radius(linearize_plant(plant, f, stepped=False), controller_gain(ctrl, f))
        for f in (1.0, 4.0)
    ]
    assert max(radii) <= st["closed_loop_spectral_radius"] + 1e-12
    # The chain's buckling load (about 3 N at N = 3) lies in the range: the paper LQR's
    # closed loop is unstable below it (the base runs away), stable where it is stiff.
    assert st["unstable_forces"]["count"] > 0 and st["unstable_forces"]["lo"] == 1.0


@pytest.mark.parametrize(
    "band", [[4.0, 1.0], [0.0, 2.0], [1.0], "1-4", [1.0, float("inf")], [True, 2.0]]
)
def test_a_bad_stability_range_is_refused(band):
    from vaisdc_mj.studies.runs.sweep import build_run

    cfg = {"controller": "lqr", "plant": {"kind": "mujoco", "segments": 1}, "stability": band}
    with pytest.raises(ConfigError, match="stability="):
        build_run(cfg)
    with pytest.raises(ConfigError, match="needs the mujoco plant"):
        build_run({"controller": "lqr", "stability": [1.0, 2.0]})


def test_a_batched_observer_run_records_its_estimation_as_a_lone_run_does():
    # The batch path kept the metrics but dropped the filter's run statistics (its
    # innovations' NIS and whiteness): the sensing table read none.
    from vaisdc_mj.studies.runs.sweep import run_batch

    cfgs = [
        {
            "controller": "lqg",
            "plant": {"kind": "mujoco", "segments": 3},
            "scenario": {
                "preset": "runout",
                "duration": 1.0,
                "sensor_noise": [1e-4, 2e-3, 0.0, 0.0],
            },
            "seed": s,
            "gap": False,
        }
        for s in (0, 1)
    ]
    batched = run_batch(cfgs)
    for cfg, b in zip(cfgs, batched, strict=True):
        alone = run_one(cfg)
        assert b["status"] == alone["status"] == "done"
        est = b["metrics"]["plant"]["estimation"]
        assert est == alone["metrics"]["plant"]["estimation"]
        assert est["innovation"]["samples"] == 50 - 1
