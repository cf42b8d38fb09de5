"""Result tables: Markdown for the results files and the terminal, CSV for every measured row."""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any


def fmt_g(value: float | None, digits: int = 3, *, infinite: str = "inf") -> str:
    """``value`` to ``digits`` significant digits; "-" for None or NaN, ``infinite`` for +inf."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, float) and math.isinf(value):
        return infinite if value > 0 else "-inf"
    return f"{value:.{digits}g}"


def fmt_result(value: float | None, digits: int = 3) -> str:
    """A measured error, step or cost: :func:`fmt_g`, with +inf (a run that diverged) as "diverged"."""
    return fmt_g(value, digits, infinite="diverged")


def fmt_count(value: float | None) -> str:
    """A rate or count with thousands separators and no decimals; "-" for None or NaN."""
    if value is None or math.isnan(value):
        return "-"
    return f"{value:,.0f}"


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> list[str]:
    """The lines of a Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return lines


def markdown_section(title: str, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> list[str]:
    """A ``##`` heading, a blank line, the table and a blank line."""
    return [f"## {title}", "", *markdown_table(header, rows), ""]


def write_csv(
    path: Path,
    rows: Iterable[Mapping[str, Any]],
    fields: Sequence[str],
    *,
    decimals: int | None = None,
) -> Path:
    """One line per row, the columns ``fields`` (missing values empty); floats rounded to ``decimals``."""
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(fields))
        writer.writeheader()
        for row in rows:
            cells = {k: row.get(k, "") for k in fields}
            if decimals is not None:
                cells = {k: round(v, decimals) if isinstance(v, float) else v for k, v in cells.items()}
            writer.writerow(cells)
    return path
