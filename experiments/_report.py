"""Writing an experiment's results: a markdown table, the JSON record and a figure.

lines = markdown_table(rows, COLUMNS)           # COLUMNS: (header, key, format) triples
print(markdown_text(title, lines))              # what the .md file holds
write_results(out, "bench_x", title, lines, record)  # -> out/bench_x.md, out/bench_x.json
publish(out, "bench_x", title, rows, COLUMNS, record)  # the three lines above
save_figure(fig, out / "bench_x.png")
print(table_row(row, COLUMNS))                  # one row of a table printed as it grows
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

Column = tuple[str, str, str | Callable[[Any], str]]  # header, row key, format spec or function


def cell(value: Any, fmt: str | Callable[[Any], str] = "") -> str:
    """One table cell: n/a for None, `fmt` applied to the value otherwise."""
    if value is None:
        return "n/a"
    if callable(fmt):
        return fmt(value)
    return format(value, fmt) if fmt else str(value)


def table_row(row: dict, columns: Sequence[Column]) -> str:
    """One markdown table line of a row dict (missing keys read as None)."""
    return "| " + " | ".join(cell(row.get(k), f) for _, k, f in columns) + " |"


def markdown_table(rows: Sequence[dict], columns: Sequence[Column]) -> list[str]:
    """Lines of a markdown table: header, separator and one line per row dict."""
    lines = ["| " + " | ".join(h for h, _, _ in columns) + " |"]
    lines.append("|" + "---|" * len(columns))
    lines.extend(table_row(row, columns) for row in rows)
    return lines


def markdown_text(title: str, lines: Sequence[str]) -> str:
    """The report text: the title, a blank line and the table lines."""
    return "\n".join([title, "", *lines])


def write_results(
    out: str | Path, stem: str, title: str, lines: Sequence[str], record: Any
) -> tuple[Path, Path]:
    """Write `out/stem.md` (title, blank line, lines) and `out/stem.json` (record)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md, js = out / f"{stem}.md", out / f"{stem}.json"
    md.write_text(markdown_text(title, lines) + "\n")
    js.write_text(json.dumps(record, indent=2) + "\n")
    return md, js


def publish(
    out: str | Path,
    stem: str,
    title: str,
    rows: Sequence[dict],
    columns: Sequence[Column],
    record: Any,
) -> None:
    """Print the report of `rows` and write it to `out/stem.md` with `record` in `out/stem.json`."""
    lines = markdown_table(rows, columns)
    print(markdown_text(title, lines))
    write_results(out, stem, title, lines, record)


def save_figure(fig, path: str | Path, dpi: int = 120) -> Path:
    """Save a matplotlib figure (tight layout) and close it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return Path(path)
