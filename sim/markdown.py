"""The one Markdown table writer: columns over rows.

Every table the project writes (an experiment's report, a generated block of the docs,
the asset library's listing) is a list of :class:`Column` rendered over a sequence of rows
by :func:`markdown_table`, so cells are formatted one way everywhere: numbers with the
column's format spec, a missing or non-finite value as an em dash.

    >>> print(markdown_table([Column("n", "landmarks"), Column("MAE", "mae", ".3f")],
    ...                      [{"landmarks": 3, "mae": 0.1234}, {"landmarks": 5, "mae": None}]), end="")
    | n | MAE |
    | --- | --- |
    | 3 | 0.123 |
    | 5 | — |
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

MISSING = "—"
"""The cell of a value that is absent, None or not finite."""


def cell(value: object, spec: str = "") -> str:
    """One table cell.

    Args:
        value: A number (formatted with ``spec``), a string (as it is), None or a
            non-finite float (:data:`MISSING`), or anything else (its ``str``).
        spec: Format spec of a number, e.g. ``".2f"``; empty: ``str`` of the value.

    Returns:
        The cell's text.

    """
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return MISSING
    if isinstance(value, bool) or not isinstance(value, int | float):
        return str(value)
    return format(value, spec)


@dataclass(frozen=True)
class Column:
    """A column of a table.

    Attributes:
        header: The column's heading.
        value: The row's key of the cell's value, or a function of the row giving it
            (a number, a string or None). A key absent from a row gives :data:`MISSING`.
        spec: Format spec of a numeric value (:func:`cell`).

    """

    header: str
    value: str | Callable[[Any], object]
    spec: str = ""

    def render(self, row: Any) -> str:
        """The cell of ``row`` in this column."""
        if callable(self.value):
            return cell(self.value(row), self.spec)
        if isinstance(row, Mapping):
            return cell(row.get(self.value), self.spec)
        raise TypeError(f"column {self.header!r} reads key {self.value!r}, but the row is a {type(row).__name__}")


def key_columns(names: Sequence[str]) -> list[Column]:
    """Columns headed by, and showing, the rows' values of ``names`` as they are."""
    return [Column(name, name) for name in names]


def markdown_table(columns: Sequence[Column], rows: Iterable[Any]) -> str:
    """The rows as a Markdown table, a line per row, each line ending in a newline.

    Args:
        columns: The columns, left to right.
        rows: The rows (mappings for key columns; anything the column functions take).

    Returns:
        The header line, the separator line and a line per row.

    Raises:
        ValueError: For a table with no columns.

    """
    if not columns:
        raise ValueError("a table needs at least one column")
    lines = ["| " + " | ".join(c.header for c in columns) + " |", "|" + " --- |" * len(columns)]
    lines += ["| " + " | ".join(c.render(row) for c in columns) + " |" for row in rows]
    return "\n".join(lines) + "\n"
