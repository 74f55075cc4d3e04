"""Every Markdown table the project ships or writes renders: header, separator and rows agree."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted(
    p for pattern in ("*.md", "docs/*.md", "models/**/*.md", "examples/**/*.md", "renders/*.md")
    for p in ROOT.glob(pattern)
)  # fmt: skip


def _cells(line: str) -> int:
    # GitHub splits a row on every pipe not escaped with a backslash, code spans included.
    body = line.strip()
    body = body[1:] if body.startswith("|") else body
    body = body[:-1] if body.endswith("|") and not body.endswith("\\|") else body
    return len(re.split(r"(?<!\\)\|", body))


def table_problems(text: str) -> list[str]:
    """What keeps a Markdown text's tables from rendering as tables (empty: none)."""
    lines = text.splitlines()
    problems, i, fence = [], 0, False
    while i < len(lines):
        line = lines[i]
        if line.lstrip().startswith("```"):
            fence = not fence
        if fence or not line.lstrip().startswith("|"):
            i += 1
            continue
        sep = lines[i + 1] if i + 1 < len(lines) else ""
        if not re.fullmatch(r"\s*\|?\s*:?-+:?\s*(\|\s*:?-+:?\s*)*\|?\s*", sep):
            problems.append(f"line {i + 1}: a row outside a table (no separator under it)")
            i += 1
            continue
        if i > 0 and lines[i - 1].strip():
            problems.append(f"line {i + 1}: a table right after a paragraph (no blank line)")
        n = _cells(line)
        if _cells(sep) != n:
            problems.append(f"line {i + 1}: {n} header cells, {_cells(sep)} separator cells")
        i += 2
        while i < len(lines) and lines[i].lstrip().startswith("|"):
            if _cells(lines[i]) != n:
                problems.append(f"line {i + 1}: {_cells(lines[i])} cells, header has {n}")
            i += 1
    return problems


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
    src = (ROOT / "vaisdc_mj/studies/gap.py").read_text()
    start = src.index('"| controller | N | base | tissue | design')
    header = src[start + 1 : src.index('",', start)].replace("\\\\", "\\")
    sep = src[src.index('"|---', start) + 1 : src.index('"]', start)]
    assert not table_problems(header + "\n" + sep)
