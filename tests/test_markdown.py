"""The one Markdown table writer (sim/markdown.py), and that no other module writes tables by hand."""

import ast
import math
from pathlib import Path

import pytest

from sim.markdown import MISSING, Column, cell, key_columns, markdown_table

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    ("value", "spec", "text"),
    [
        (0.12345, ".3f", "0.123"),
        (3, "", "3"),
        (1234567, ",", "1,234,567"),
        (0.5, ".0%", "50%"),
        (0.1, "", "0.1"),
        ("ppo-att", ".2f", "ppo-att"),
        (True, ".2f", "True"),
        (None, ".2f", MISSING),
        (math.nan, ".2f", MISSING),
        (math.inf, "", MISSING),
    ],
)
def test_cells(value, spec, text):
    assert cell(value, spec) == text


def test_table_of_keys_and_functions():
    rows = [{"n": 3, "mae": 0.1234, "name": "a"}, {"n": 5, "name": "b"}]
    columns = [Column("n", "n"), Column("MAE", "mae", ".2f"), Column("twice", lambda r: 2 * r["n"])]
    assert markdown_table(columns, rows) == (
        "| n | MAE | twice |\n| --- | --- | --- |\n| 3 | 0.12 | 6 |\n| 5 | — | 10 |\n"
    )
    assert markdown_table(key_columns(["name"]), rows) == "| name |\n| --- |\n| a |\n| b |\n"
    assert markdown_table(key_columns(["name"]), []) == "| name |\n| --- |\n"


def test_bad_tables_are_refused():
    with pytest.raises(ValueError, match="at least one column"):
        markdown_table([], [{"a": 1}])
    with pytest.raises(TypeError, match="reads key 'a'"):
        markdown_table([Column("a", "a")], [(1, 2)])


def _code_strings(path: Path) -> list[str]:
    """String constants of a module, less its docstrings (which may show a table)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                docstrings.add(id(body[0].value))
    return [
        n.value
        for n in ast.walk(tree)
        if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docstrings
    ]


def test_no_module_writes_a_table_by_hand():
    """The separator line of a Markdown table is written in one place."""
    writers = sorted(
        str(path.relative_to(ROOT))
        for package in ("sim", "perception", "policies", "scripts")
        for path in (ROOT / package).rglob("*.py")
        if any("--- |" in s for s in _code_strings(path))
    )
    assert writers == ["sim/markdown.py"]
