"""The one fan-out: no orphans when killed, dead workers' jobs run again, nothing half-written."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import psutil
import pytest

from vaisdc_mj.cli import main
from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.studies.runs.fanout import WorkerDied, check_scheduler, fan_out

ROOT = Path(__file__).resolve().parents[2]


def _suicidal(job):
    """Job ``(k, marker)``: the first time job 2 runs, its worker is killed."""
    k, marker = job
    if k == 2 and not os.path.exists(marker):
        Path(marker).write_text("")
        os.kill(os.getpid(), signal.SIGKILL)
    return k * k


def _always_dies(job):
    os.kill(os.getpid(), signal.SIGKILL)


def test_a_dead_workers_jobs_run_again(tmp_path):
    marker = str(tmp_path / "died")
    got = dict(fan_out(_suicidal, [(k, marker) for k in range(6)], workers=2))
    assert Path(marker).exists()  # a worker did die
    assert {j[0]: r for j, r in got.items()} == {k: k * k for k in range(6)}


def test_workers_that_keep_dying_end_in_one_error():
    with pytest.raises(WorkerDied, match="died 2 times"):
        list(fan_out(_always_dies, [1, 2, 3], workers=2, retries=1))


def _gone(pids, timeout):
    deadline = time.time() + timeout
    while time.time() < deadline:
        alive = [p for p in pids if psutil.pid_exists(p) and psutil.Process(p).status() != "zombie"]
        if not alive:
            return True
        time.sleep(0.2)
    return False


def _children_of(pid, n, timeout=60):
    deadline = time.time() + timeout
    while time.time() < deadline:
        try:
            kids = psutil.Process(pid).children(recursive=True)
        except psutil.NoSuchProcess:
            return []
        if len(kids) >= n:
            return [k.pid for k in kids]
        time.sleep(0.2)
    return []


def test_pool_workers_die_with_a_killed_parent(tmp_path):
    script = textwrap.dedent(
        """
        import time
        from vaisdc_mj.studies.runs.fanout import fan_out
        for _ in fan_out(time.sleep, [30.0] * 4, workers=2):
            pass
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=ROOT)
    kids = _children_of(proc.pid, 2)
    assert len(kids) >= 2
    os.kill(proc.pid, signal.SIGKILL)  # the parent alone, as a kill -9 of the command does
    proc.wait()
    assert _gone(kids, 10), f"orphans: {kids}"


EPISODES = ["--controllers", "lqr,pid", "--episodes", "40", "--segments", "1"]


def test_a_killed_evaluation_leaves_no_orphans_and_no_stale_result(tmp_path):
    out = tmp_path / "ev"
    out.mkdir()
    (out / "evaluation.json").write_text(json.dumps({"episodes": 4}))  # an earlier, complete one
    cmd = [
        sys.executable,
        "-m",
        "vaisdc_mj",
        "evaluate",
        "--task",
        "soft_tool/runout_force",
        *EPISODES,
        "--workers",
        "2",
        "--out",
        str(out),
    ]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kids = _children_of(proc.pid, 2, timeout=120)
    assert len(kids) >= 2, "the evaluation never started its pool"
    assert (out / "provenance.json").exists()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert _gone(kids, 10), f"orphans: {kids}"
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["config"]["episodes"] == 40
    assert not (out / "evaluation.json").exists()  # the old 4-episode file is not beside it


def test_a_killed_compare_leaves_no_partial_metrics(tmp_path, monkeypatch):
    import vaisdc_mj.studies.runs.experiment as experiment

    calls = []
    real = experiment.simulate

    def dies_on_second(*a, **k):
        # Calls 1-2: each controller's dry control period (before any write); 3-4 the runs.
        calls.append(1)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(experiment, "simulate", dies_on_second)
    out = tmp_path / "c"
    out.mkdir()
    (out / "metrics.json").write_text("{}")  # an earlier run's
    cfg = tmp_path / "c.toml"
    cfg.write_text('[scenario]\npreset = "linear"\nduration = 0.2\n')
    args = [
        "compare",
        "--config",
        str(cfg),
        "--controllers",
        "lqr,pid",
        "--no-figures",
        "--out",
        str(out),
    ]
    assert main(args) == 130
    assert not (out / "metrics.json").exists()
    assert (out / "provenance.json").exists()


def test_a_full_disk_is_one_line(tmp_path, capsys):
    out = tmp_path / "c"
    out.mkdir()
    # /dev/full answers every write with ENOSPC: the provenance's temporary file is it.
    (out / ".provenance.json.partial").symlink_to("/dev/full")
    cfg = tmp_path / "c.toml"
    cfg.write_text('[scenario]\npreset = "linear"\nduration = 0.2\n')
    rc = main(["compare", "--config", str(cfg), "--controllers", "lqr", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 1
    assert len(err.splitlines()) == 1 and "No space left on device" in err
    assert "provenance.json" in err  # the file it was writing
    assert not (out / ".provenance.json.partial").exists()  # its temporary removed


def test_an_address_that_is_not_a_dask_scheduler_is_refused_quickly():
    import socket

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)  # accepts connections, never speaks Dask's protocol
    port = srv.getsockname()[1]
    t0 = time.monotonic()
    try:
        with pytest.raises(ConfigError, match="did not answer as a Dask scheduler"):
            check_scheduler(f"127.0.0.1:{port}", timeout=2.0)
    finally:
        srv.close()
    assert time.monotonic() - t0 < 30


def test_a_sweep_survives_a_killed_worker(tmp_path):
    cfg = tmp_path / "s.toml"
    cfg.write_text(
        textwrap.dedent(
            """
            [sweep]
            mode = "grid"
            [base]
            controller = "lqr"
            plant.kind = "mujoco"
            plant.tissue = "ideal"
            scenario.duration = 2.0
            [grid]
            controller = ["pid", "lqr"]
            "plant.segments" = [1, 2, 3, 4]
            "scenario.preset" = ["linear", "runout"]
            """
        )
    )
    db = tmp_path / "r.sqlite"
    cmd = [
        sys.executable,
        "-m",
        "vaisdc_mj",
        "sweep",
        str(cfg),
        "--db",
        str(db),
        "--workers",
        "2",
        "--no-batch",
    ]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    kids = _children_of(proc.pid, 2, timeout=120)
    assert kids
    os.kill(kids[0], signal.SIGKILL)  # one worker, not the sweep
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err.decode()[-2000:]
    assert b"Traceback" not in err
    assert b"16 done, 0 failed" in out
