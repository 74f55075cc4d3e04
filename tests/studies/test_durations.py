"""--duration on compare, gap, envelope and sensing: every run as long as asked."""

import json
import sys
from pathlib import Path

import pytest

from vaisdc_mj.cli import main

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from mdtables import table_problems  # noqa: E402


def test_gap_runs_last_the_duration(tmp_path):
    out = tmp_path / "gap"
    assert (
        main(
            [
                "gap",
                "--segments",
                "1",
                "--controllers",
                "lqr",
                "--duration",
                "1.2",
                "--workers",
                "1",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    import pyarrow.parquet as pq

    rows = pq.read_table(out / "runs.parquet").to_pylist()
    durations = {v for r in rows for k, v in r.items() if k.endswith(".duration")}
    assert durations == {1.2}
    assert not table_problems((out / "gap.md").read_text())


def test_envelope_runs_last_the_duration(tmp_path):
    out = tmp_path / "env"
    assert (
        main(
            [
                "envelope",
                "--controllers",
                "lqr",
                "--plant",
                "paper",
                "--iterations",
                "1",
                "--duration",
                "2",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    res = json.loads((out / "envelope.json").read_text())
    assert res["envelopes"]["lqr"]["constant"]["duration"] == 2.0
    assert res["config"]["duration"] == 2.0
    assert not table_problems((out / "envelope.md").read_text())


@pytest.mark.slow
def test_sensing_runs_last_the_duration(tmp_path):
    out = tmp_path / "sen"
    assert (
        main(
            [
                "sensing",
                "--segments",
                "2",
                "--seeds",
                "2",
                "--duration",
                "0.6",
                "--workers",
                "1",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    import sqlite3

    con = sqlite3.connect(out / "sensing.sqlite")
    cfgs = [json.loads(c) for (c,) in con.execute("select config from runs")]
    assert not table_problems((out / "sensing.md").read_text())
    assert cfgs and {c["scenario"]["duration"] for c in cfgs} == {0.6}


@pytest.mark.parametrize("value", ["0", "-2", "2.005", "nan"])
def test_a_bad_duration_is_one_line_before_any_write(tmp_path, capsys, value):
    for cmd in (["compare"], ["gap", "--segments", "1"], ["envelope"]):
        out = tmp_path / cmd[0]
        assert main([*cmd, "--duration", value, "--out", str(out)]) == 2
        err = [x for x in capsys.readouterr().err.splitlines() if not x.startswith("[vaisdc")]
        assert len(err) == 1 and ("duration" in err[0] or "finite" in err[0]), err
        assert not out.exists()
