"""Provenance names what shaped a number; results of two environments are never mixed silently."""

import json
import sqlite3
import subprocess
from importlib import metadata
from pathlib import Path

import mujoco
import pytest

from vaisdc_mj.cli import main
from vaisdc_mj.model.provenance import PACKAGES, code_revision, environment, fingerprint, versions
from vaisdc_mj.model.threads import BLAS_THREAD_VARS, blas_threads
from vaisdc_mj.studies.runs.sweep import db_environments, read_results

ROOT = Path(__file__).resolve().parents[2]

TINY = """
[sweep]
mode = "grid"
[base]
controller = "lqr"
plant.kind = "paper"
scenario.duration = 0.2
[grid]
controller = ["pid", "lqr"]
"""


def _git_head():
    try:
        return subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def test_versions_name_every_package_that_shapes_a_number():
    v = versions()
    assert v["mujoco"] == mujoco.__version__
    for name in PACKAGES:
        assert v[name] == metadata.version(name)  # all installed by the lock
    assert {"python", "vaisdc_mj"} <= set(v)
    assert v["blas_threads"] == blas_threads() == "1"  # as the command line sets it
    assert fingerprint() == fingerprint(dict(v)) and len(fingerprint()) == 12
    assert fingerprint({**v, "mujoco": "4.0.1"}) != fingerprint()
    assert fingerprint({**v, "blas_threads": "2"}) != fingerprint()


def test_the_commit_is_the_checkouts():
    head = _git_head()
    rev = code_revision()
    if head is None:  # an installed copy, not a checkout: said so, not guessed
        assert rev == {"commit": None, "dirty": None}
    else:
        assert rev["commit"] == head and isinstance(rev["dirty"], bool)


def test_compare_outputs_name_mujoco_and_the_commit(tmp_path):
    out = tmp_path / "c"
    cfg = tmp_path / "c.toml"
    cfg.write_text('[scenario]\npreset = "linear"\nduration = 0.2\n')
    args = [
        "compare",
        "--config",
        str(cfg),
        "--controllers",
        "lqr",
        "--plant",
        "mujoco",
        "--segments",
        "1",
        "--no-figures",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    for name in ("provenance.json", "metrics.json"):
        doc = json.loads((out / name).read_text())
        assert doc["versions"]["mujoco"] == mujoco.__version__
        assert doc["versions"]["dm-control"] == metadata.version("dm-control")
        assert doc["fingerprint"] == fingerprint()
        assert doc["code"] == code_revision()


def _fake_other_environment(db: Path) -> str:
    """Mark every row of ``db`` as made under MuJoCo 4.0.1 (an upgrade since)."""
    other = {**versions(), "mujoco": "4.0.1"}
    fp = fingerprint(other)
    con = sqlite3.connect(db)
    con.execute("UPDATE runs SET env = ?", (fp,))
    con.execute("INSERT INTO environments VALUES (?, ?, NULL)", (fp, json.dumps(other)))
    con.commit()
    con.close()
    return fp


def test_a_sweep_resumed_under_another_environment_is_refused(tmp_path, capsys):
    cfg = tmp_path / "s.toml"
    cfg.write_text(TINY)
    db = tmp_path / "s.sqlite"
    assert main(["sweep", str(cfg), "--db", str(db), "--workers", "1"]) == 0
    assert db_environments(db) == {fingerprint(): versions()}
    old = _fake_other_environment(db)
    con = sqlite3.connect(db)
    con.execute("DELETE FROM runs WHERE config LIKE '%\"pid\"%'")  # one run left to do
    con.commit()
    con.close()
    prov = db.with_name(db.name + ".json")
    before = (db.read_bytes(), prov.read_bytes())
    capsys.readouterr()
    assert main(["sweep", str(cfg), "--db", str(db), "--workers", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert old in err and "mujoco 4.0.1 -> " + mujoco.__version__ in err
    assert "--allow-env-change" in err
    assert (db.read_bytes(), prov.read_bytes()) == before  # nothing written
    # Mixing on purpose: the new run carries this environment's fingerprint.
    assert main(["sweep", str(cfg), "--db", str(db), "--workers", "1", "--allow-env-change"]) == 0
    envs = {r["env"] for r in read_results(db)}
    assert envs == {old, fingerprint()}
    capsys.readouterr()
    assert main(["sweep-report", "--db", str(db), "--out", str(tmp_path / "rep")]) == 0
    shown = capsys.readouterr().out
    assert f"environment {old}: 1 runs" in shown and "mujoco 4.0.1" in shown
    assert f"environment {fingerprint()}: 1 runs" in shown


def test_a_database_from_before_fingerprints_counts_as_unknown(tmp_path, capsys):
    db = tmp_path / "old.sqlite"
    con = sqlite3.connect(db)
    con.execute(
        "CREATE TABLE runs (hash TEXT PRIMARY KEY, sweep TEXT, config TEXT NOT NULL, "
        "status TEXT NOT NULL, metrics TEXT, error TEXT, wall_s REAL)"
    )
    con.execute("INSERT INTO runs VALUES ('h', 's', '{}', 'done', NULL, NULL, 0.1)")
    con.commit()
    con.close()
    assert db_environments(db) == {"unknown": {}}
    cfg = tmp_path / "s.toml"
    cfg.write_text(TINY)
    assert main(["sweep", str(cfg), "--db", str(db)]) == 2
    assert "environment unknown" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["directory", "text"])
def test_a_db_that_is_not_a_database_is_one_line(tmp_path, capsys, kind):
    db = tmp_path / "x.sqlite"
    if kind == "directory":
        db.mkdir()
    else:
        db.write_text("not a database\n")
    cfg = tmp_path / "s.toml"
    cfg.write_text(TINY)
    assert main(["sweep", str(cfg), "--db", str(db)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(db) in err
    assert not db.with_name(db.name + ".json").exists()


def test_environment_is_what_provenance_records():
    env = environment()
    assert env["versions"] == versions() and env["fingerprint"] == fingerprint()


_THREADS_PROBE = """
import os
import vaisdc_mj.cli
import numpy as np
a = np.ones((600, 600))
a @ a  # large enough for OpenBLAS to start its threads, where it may
threads = [int(x.split()[1]) for x in open("/proc/self/status") if x.startswith("Threads:")]
from vaisdc_mj.model.threads import blas_threads
print(blas_threads(), os.environ.get("OPENBLAS_NUM_THREADS"), threads[0])
"""


def _probe(env: dict[str, str]) -> list[str]:
    import os
    import sys

    base = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARS}
    return subprocess.run(
        [sys.executable, "-c", _THREADS_PROBE],
        env={**base, **env},
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads /proc (Linux)")
def test_the_command_line_runs_one_blas_thread():
    # One thread in all: OpenBLAS started none of its own (it does on 2 or more cores).
    assert _probe({}) == ["1", "1", "1"]


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads /proc (Linux)")
def test_a_users_thread_setting_is_kept():
    setting, openblas, _ = _probe({"OMP_NUM_THREADS": "2"})
    assert (setting, openblas) == ("2", "None")
