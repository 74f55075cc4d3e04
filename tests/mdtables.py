"""A Markdown table checker for the tests: what keeps a table from rendering."""

import re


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
