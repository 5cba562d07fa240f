"""The table writer: the committed docs match their summaries, and a drifted number is caught and named."""

import json
import shutil
from pathlib import Path

import pytest

from policies.experiments import tables

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def docs(tmp_path: Path) -> Path:
    """A copy of docs/*.md and docs/results/ to edit."""
    out = tmp_path / "docs"
    out.mkdir()
    for path in tables.documents(ROOT / "docs"):
        shutil.copy(path, out / path.name)
    shutil.copytree(ROOT / "docs" / "results", out / "results")
    return out


def check(docs: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = tables.main(["--check", "--docs", str(docs), "--results", str(docs / "results")])
    return code, capsys.readouterr().err


def test_committed_docs_match_their_summaries(capsys: pytest.CaptureFixture[str]) -> None:
    assert tables.main(["--check"]) == 0, capsys.readouterr().err


def test_every_table_is_used_and_every_block_is_known() -> None:
    names = set()
    for path in tables.documents(ROOT / "docs"):
        names |= {m["name"] for m in tables.BLOCK.finditer(path.read_text(encoding="utf-8"))}
    assert names == set(tables.TABLES)


def test_an_edited_number_is_named_and_regenerating_restores_it(docs: Path, capsys: pytest.CaptureFixture[str]) -> None:
    results = docs / "RESULTS.md"
    committed = results.read_text(encoding="utf-8")
    row = "| realistic | 5 | 69.93 / 0.100 |"
    assert row in committed
    results.write_text(committed.replace(row, "| realistic | 5 | 69.94 / 0.100 |"), encoding="utf-8")

    code, err = check(docs, capsys)
    assert code == 1
    assert f"{results}: transfer-methods" in err
    assert "transfer-policy" not in err
    assert "python -m policies.experiments.tables" in err

    assert tables.main(["--docs", str(docs), "--results", str(docs / "results")]) == 0
    assert results.read_text(encoding="utf-8") == committed
    assert check(docs, capsys)[0] == 0


def test_a_changed_summary_makes_the_block_stale(docs: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = docs / "results" / "transfer.json"
    summary = json.loads(path.read_text(encoding="utf-8"))
    row = next(r for r in summary["results"] if r["env"] == "mujoco" and r["method"] == "random")
    row["mae"] += 0.01
    path.write_text(json.dumps(summary), encoding="utf-8")
    code, err = check(docs, capsys)
    assert code == 1
    assert "transfer-methods" in err and "transfer-policy" not in err


def test_an_unknown_table_is_a_clear_error(docs: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (docs / "NEW.md").write_text("text\n\n<!-- table: no-such-table -->\n<!-- /table -->\n", encoding="utf-8")
    code, err = check(docs, capsys)
    assert code == 2
    assert "NEW.md:3: unknown table 'no-such-table'" in err
    assert "transfer-policy" in err  # the known names are listed


def test_a_missing_results_file_is_a_clear_error(docs: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = (docs / "RESULTS.md").read_text(encoding="utf-8")
    (docs / "results" / "transfer.json").unlink()
    code, err = check(docs, capsys)
    assert code == 2
    assert "transfer.json is missing" in err
    assert tables.main(["--docs", str(docs), "--results", str(docs / "results")]) == 2
    assert (docs / "RESULTS.md").read_text(encoding="utf-8") == before


def test_an_unclosed_block_is_a_clear_error(docs: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (docs / "NEW.md").write_text("<!-- table: transfer-policy -->\n| a |\n", encoding="utf-8")
    code, err = check(docs, capsys)
    assert code == 2
    assert "NEW.md:1: table block 'transfer-policy' has no closing" in err


@pytest.mark.parametrize("kind", ["exploration", "transfer"])
def test_import_keeps_the_summary_and_drops_the_episodes(tmp_path: Path, kind: str) -> None:
    summary = json.loads((ROOT / "docs" / "results" / f"{kind}.json").read_text(encoding="utf-8"))
    full = {k: v for k, v in summary.items() if k != "source"}
    if kind == "transfer":
        full["model"] = "/elsewhere/checkout/" + summary["model"]
        full["results"] = [{**r, "episodes": [{"reward": 1.0}] * 3} for r in summary["results"]]
    else:
        full["pretrained"] = {rho: "/elsewhere/checkout/" + path for rho, path in summary["pretrained"].items()}
        full["per_episode"] = [{"method": "joint-greedy", "rho": 0.2, "reward": [1.0] * 30}]
    (tmp_path / "results.json").write_text(json.dumps(full), encoding="utf-8")

    written = tables.import_results(kind, tmp_path / "results.json", tmp_path, "the command", "abc1234")

    assert written == tmp_path / f"{kind}.json"
    imported = json.loads(written.read_text(encoding="utf-8"))
    assert imported["source"] == {"command": "the command", "commit": "abc1234"}
    assert {k: v for k, v in imported.items() if k != "source"} == {k: v for k, v in summary.items() if k != "source"}


def test_importing_the_wrong_kind_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    shutil.copy(ROOT / "docs" / "results" / "exploration.json", tmp_path / "results.json")
    code = tables.main(["--import-transfer", str(tmp_path / "results.json"), "--results", str(tmp_path)])
    assert code == 2
    assert "is not a transfer evaluation's output" in capsys.readouterr().err
    assert not (tmp_path / "transfer.json").exists()


def test_the_joint_models_summary_is_the_committed_manifests(tmp_path: Path) -> None:
    committed = json.loads((ROOT / "docs" / "results" / "joint-models.json").read_text(encoding="utf-8"))
    written = tables.import_results("joint-models", ROOT / "policies" / "pretrained", tmp_path, commit="abc1234")
    imported = json.loads(written.read_text(encoding="utf-8"))
    assert imported["models"] == committed["models"]
    assert len(imported["models"]) == 6


def test_a_folder_without_joint_models_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(tables.TableError, match="is missing"):
        tables.import_results("joint-models", tmp_path, tmp_path)
