"""The sweep export, called directly on a small sweep: the flat table equals the records."""

import csv
import json

import pyarrow.parquet as pq

from vaisdc_mj.studies.runs.sweep import expand, load_sweep, read_results, run_sweep
from vaisdc_mj.studies.runs.sweepreport import export, flat_rows


def _db(tmp_path):
    sweep = tmp_path / "t.toml"
    sweep.write_text(
        '[sweep]\nname = "t"\n[base]\nplant.kind = "paper"\nscenario.duration = 1.0\n'
        '[grid]\ncontroller = ["lqr", "pid"]\n"scenario.preset" = ["linear", "runout"]\n'
    )
    spec = load_sweep(sweep)
    db = tmp_path / "t.sqlite"
    counts = run_sweep(expand(spec), db, name="t", workers=1)
    assert counts["done"] == 4
    return db


def test_the_flat_rows_carry_every_run_its_config_and_metrics(tmp_path):
    db = _db(tmp_path)
    rows, records = flat_rows(db), read_results(db)
    assert len(rows) == len(records) == 4
    by_hash = {r["hash"]: r for r in records}
    for row in rows:
        rec = by_hash[row["hash"]]
        assert row["status"] == "done" and row["cfg.controller"] == rec["config"]["controller"]
        assert row["m.plant.iae"] == rec["metrics"]["plant"]["iae"]
    assert {r["cfg.controller"] for r in rows} == {"lqr", "pid"}


def test_the_export_writes_csv_and_parquet_equal_to_the_rows(tmp_path):
    db = _db(tmp_path)
    paths = export(db, tmp_path / "out")
    assert [p.name for p in paths] == ["runs.csv", "runs.parquet", "iae_by_field.png"]
    rows = {r["hash"]: r for r in flat_rows(db)}
    with (tmp_path / "out" / "runs.csv").open() as fh:
        got = list(csv.DictReader(fh))
    assert len(got) == 4
    for r in got:
        assert float(r["m.plant.iae"]) == rows[r["hash"]]["m.plant.iae"]
    table = pq.read_table(tmp_path / "out" / "runs.parquet").to_pylist()
    assert sorted(t["hash"] for t in table) == sorted(rows)
    for t in table:
        assert t["m.plant.iae"] == rows[t["hash"]]["m.plant.iae"]
    assert (tmp_path / "out" / "iae_by_field.png").stat().st_size > 1000
    json.dumps(list(rows.values()), default=str)  # (a row is plain data)
