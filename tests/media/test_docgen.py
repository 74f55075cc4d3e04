"""Docs that regenerate: the committed figures are what their JSON gives."""

import json
import shutil
from pathlib import Path

import pytest

from vaisdc_mj.media.docgen import regenerate, stale_blocks
from vaisdc_mj.model.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"


def test_the_committed_docs_are_what_their_json_gives():
    # `make docs` (vaisdc-mj docs) rebuilds every marked block from docs/data; a block
    # edited by hand, or JSON refreshed without the docs, fails here.
    assert stale_blocks(DOCS, DOCS / "data") == []
    blocks = "".join(p.read_text() for p in DOCS.glob("*.md")).count("<!-- gen: ")
    assert blocks >= 2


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
