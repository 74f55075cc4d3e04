"""Docs that regenerate: the committed figures are what their JSON gives."""

import json
import shutil
from pathlib import Path

import pytest

from vaisdc_mj.model.errors import ConfigError
from vaisdc_mj.studies.docgen import BLOCKS, REPORT_FILES, collect, regenerate, stale_blocks

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"


def test_the_committed_docs_are_what_their_json_gives():
    # `make docs` (vaisdc-mj docs) rebuilds every marked block from docs/data; a block
    # edited by hand, or JSON refreshed without the docs, fails here.
    assert stale_blocks(DOCS, DOCS / "data") == []
    text = "".join(p.read_text() for p in DOCS.glob("*.md"))
    for name in BLOCKS:  # every renderer has a block in the docs
        assert f"<!-- gen: {name} " in text, name


def test_a_number_that_moves_in_the_json_makes_its_block_stale(tmp_path):
    docs = tmp_path / "docs"
    shutil.copytree(DOCS, docs)
    sim = docs / "data" / "bench_sim.json"
    doc = json.loads(sim.read_text())
    doc["results"]["N10"]["bare_mj_step_per_s"] *= 1.5
    sim.write_text(json.dumps(doc))
    assert stale_blocks(docs, docs / "data") == ["benchmarks.md:bench-sim"]
    assert "benchmarks.md:bench-sim" in regenerate(docs, docs / "data")
    assert stale_blocks(docs, docs / "data") == []
    assert (
        f"{doc['results']['N10']['bare_mj_step_per_s']:,.0f}"
        in (docs / "benchmarks.md").read_text()
    )


def test_a_block_without_its_json_is_one_line(tmp_path):
    (tmp_path / "a.md").write_text("<!-- gen: bench-sim none.json -->\n<!-- /gen -->\n")
    with pytest.raises(ConfigError, match="none.json' does not exist") as e:
        stale_blocks(tmp_path, tmp_path)
    assert "\n" not in str(e.value)
    (tmp_path / "a.md").write_text("<!-- gen: nothing x.json -->\n<!-- /gen -->\n")
    with pytest.raises(ConfigError, match="doc block 'nothing'"):
        stale_blocks(tmp_path, tmp_path)


def test_a_claim_that_moves_in_the_main_jobs_json_moves_its_cell(tmp_path):
    docs = tmp_path / "docs"
    shutil.copytree(DOCS, docs)
    path = docs / "data" / "claims.json"
    doc = json.loads(path.read_text())
    row = next(
        r
        for r in doc["claims"]
        if (r["claim"], r["scenario"], r["baseline"]) == ("deformation_error", "runout", "pid")
    )
    row["measured"], row["verdict"] = 0.8, "holds"
    path.write_text(json.dumps(doc))
    assert stale_blocks(docs, docs / "data") == ["findings.md:claims"]
    regenerate(docs, docs / "data")
    assert "| -80.0%: holds |" in (docs / "findings.md").read_text()


def test_collect_takes_a_main_job_and_benches_in_and_refuses_others(tmp_path):
    report = tmp_path / "report"
    sources: dict[str, dict] = {}  # (one file may feed several: the claims and the VAE's)
    for src, key in REPORT_FILES.values():
        sources.setdefault(src, {"cells": []}).update({key: [1]} if key else {})
    for src, doc in sources.items():
        (report / src).parent.mkdir(parents=True, exist_ok=True)
        (report / src).write_text(json.dumps(doc))
    (report / "provenance.json").write_text(
        json.dumps({"code": {"commit": "abc1234"}, "versions": {"mujoco": "4.1.0"}})
    )
    bench = tmp_path / "eval.json"
    bench.write_text(json.dumps({"benchmark": "eval", "results": {}}))
    data = tmp_path / "data"
    out = collect(data, report=report, benches=(bench,))
    assert sorted(p.name for p in out) == sorted(["bench_eval.json", *REPORT_FILES])
    assert json.loads((data / "claims.json").read_text())["claims"] == [1]
    assert json.loads((data / "bench_eval.json").read_text())["benchmark"] == "eval"
    other = tmp_path / "mpc.json"
    other.write_text(json.dumps({"benchmark": "flex"}))
    fresh = tmp_path / "fresh"
    with pytest.raises(ConfigError, match="not a bench record the docs use"):
        collect(fresh, benches=(other,))
    with pytest.raises(ConfigError, match="not a main job's output"):
        collect(fresh, report=tmp_path)
    gap = tmp_path / "gap"
    gap.mkdir()
    (gap / "gap.json").write_text("[]")
    plant = {"segments": 10, "base": "clamped", "tissue": "axial"}
    runs = [
        {"scenario": {"preset": p}, "controller": "lqr", "plant": plant}
        for p in ("runout", "linear")
    ]
    prov = {"command": "gap", "code": {}, "versions": {}, "config": {"runs": runs}}
    (gap / "provenance.json").write_text(json.dumps(prov))
    with pytest.raises(ConfigError, match="one scenario preset is expected"):
        collect(fresh, studies=(gap,))
    assert not fresh.exists()  # refused before anything is written
    prov["config"]["runs"] = runs[:1]
    (gap / "provenance.json").write_text(json.dumps(prov))
    (out,) = collect(fresh, studies=(gap,))
    assert out.name == "gap_runout_order4.json"  # one chain: a closure at a model order
    doc = json.loads(out.read_text())
    assert doc["scenario"] == "runout"
    assert doc["command"] == (
        "vaisdc-mj gap --close --scenario runout --controllers lqr --segments 10 "
        "--base clamped --tissue axial --order 4"
    )


def test_the_docs_command_checks_without_writing(capsys):
    from vaisdc_mj.cli import main

    assert main(["docs", "--check", "--docs", str(DOCS)]) == 0
    assert main(["docs", "--check", "--bench", "x.json"]) == 2
    err = capsys.readouterr().err
    assert "--check takes no --report, --bench or --study" in err and err.count("\n") == 1


def test_a_study_the_docs_do_not_use_is_refused(tmp_path):
    (tmp_path / "provenance.json").write_text(json.dumps({"command": "sweep"}))
    with pytest.raises(ConfigError, match="the output of 'sweep'; expected one of: gap"):
        collect(tmp_path / "data", studies=(tmp_path,))


def test_a_compare_run_is_named_by_its_plant_noise_and_sensor_model(tmp_path):
    (tmp_path / "metrics.json").write_text(json.dumps({"controllers": {}}))
    cfg = {
        "plant": "mujoco",
        "plant_settings": {"segments": 10},
        "controllers": ["lqg"],
        "controller_settings": {"lqg": {"kalman": {"sensors": ["encoder", "base-moment"]}}},
        "scenario": {
            "sensor_noise": [0.0, 0.0, 0.0, 0.0],
            "sensors": {"base-moment": {"delay": 2, "bias": 0.0, "rate_hz": None}},
        },
    }
    prov = {"command": "compare", "code": {}, "versions": {}, "config": cfg}
    (tmp_path / "provenance.json").write_text(json.dumps(prov))
    (out,) = collect(tmp_path / "data", studies=(tmp_path,))
    assert out.name == "compare_mujoco_N10_lqg-encoder.base-moment_base-moment-delay2.json"
