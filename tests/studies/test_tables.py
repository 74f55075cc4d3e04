"""Per-run and per-episode tables as CSV and Parquet, equal to the JSON beside them."""

import csv
import json

import pyarrow.parquet as pq
import pytest

from vaisdc_mj.cli import main
from vaisdc_mj.model.provenance import flatten, write_table


def _read(stem):
    with stem.with_suffix(".csv").open() as fh:
        rows = list(csv.DictReader(fh))
    return rows, pq.read_table(stem.with_suffix(".parquet")).to_pylist()


def test_write_table_unions_columns_and_keeps_values(tmp_path):
    rows = [{"a": 1, "m": {"x": 0.5}}, {"a": 2, "b": "t", "m": {"x": None}, "l": [1, 2]}]
    write_table(tmp_path / "t", rows)
    c, p = _read(tmp_path / "t")
    assert list(c[0]) == ["a", "m.x", "b", "l"] and c[1]["l"] == "[1, 2]" and c[0]["b"] == ""
    assert p[0] == {"a": 1, "m.x": 0.5, "b": None, "l": None} and p[1]["b"] == "t"
    assert not list(tmp_path.glob(".*partial"))


def test_compare_and_evaluate_tables_equal_their_json(tmp_path):
    out = tmp_path / "cmp"
    assert (
        main(
            [
                "compare",
                "--scenario",
                "runout",
                "--controllers",
                "pid,lqr",
                "--no-figures",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    metrics = json.loads((out / "metrics.json").read_text())["controllers"]
    c, p = _read(out / "metrics")
    assert [r["controller"] for r in p] == ["pid", "lqr"]
    for r in p:
        want = flatten(metrics[r["controller"]])
        assert r["iae"] == want["iae"] and r["energy"] == want["energy"]
    assert float(c[1]["iae"]) == pytest.approx(metrics["lqr"]["iae"], rel=1e-15)
    ev = tmp_path / "ev"
    assert (
        main(
            [
                "evaluate",
                "--task",
                "soft_tool/runout_force",
                "--controllers",
                "lqr,random",
                "--episodes",
                "3",
                "--segments",
                "1",
                "--time-limit",
                "0.6",
                "--workers",
                "1",
                "--out",
                str(ev),
            ]
        )
        == 0
    )
    rec = json.loads((ev / "evaluation.json").read_text())
    _, p = _read(ev / "episodes")
    assert len(p) == 6 and [r["episode"] for r in p] == [0, 1, 2, 0, 1, 2]
    for r in p:
        ep = rec["controllers"][r["controller"]]["per_episode"][r["episode"]]
        assert r["return"] == ep["return"] and r["metrics.iae"] == ep["metrics"]["iae"]


def test_gap_runs_table(tmp_path):
    out = tmp_path / "gap"
    assert (
        main(
            [
                "gap",
                "--segments",
                "1",
                "--controllers",
                "lqr",
                "--scenario",
                "runout",
                "--workers",
                "1",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    _, p = _read(out / "runs")
    assert len(p) == 1 and p[0]["status"] == "done"
    assert any(k.endswith("iae") for k in p[0])
