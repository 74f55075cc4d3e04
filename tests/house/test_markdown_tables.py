"""Every Markdown table the project ships or writes renders: header, separator and rows agree."""

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from mdtables import table_problems  # noqa: E402

SHIPPED = sorted(
    p
    for pattern in ("*.md", "docs/*.md", "models/**/*.md", "examples/**/*.md", "renders/*.md")
    for p in ROOT.glob(pattern)
)


def test_the_checker_can_fail():
    assert table_problems("| a | b |\n|---|\n| 1 | 2 |")
    assert table_problems("text\n| a |\n|---|")
    assert table_problems("| a | `|x|` |\n|---|---|")
    assert not table_problems("| a | `\\|x\\|` |\n|---|---|\n| 1 | 2 |")


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.relative_to(ROOT)))
def test_shipped_tables_render(path):
    assert not table_problems(path.read_text()), table_problems(path.read_text())


def test_the_closure_table_renders():
    # Its header, as gap.py writes it (the closure needs minutes to run; its lines are data).
    src = (ROOT / "vaisdc_mj/studies/analyses/gap.py").read_text()
    start = src.index('"| controller | N | base | tissue | design')
    header = src[start + 1 : src.index('",', start)].replace("\\\\", "\\")
    sep_at = src.index('"|---', start) + 1
    sep = src[sep_at : src.index('"', sep_at)]
    assert not table_problems(header + "\n" + sep)
