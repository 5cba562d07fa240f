import json
import os
import stat

import pytest

from sim import io


def mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


def test_atomic_writes_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        io.atomic_write_json(tmp_path / "a.json", {"x": 1})
        io.atomic_write_text(tmp_path / "b.md", "hi")
    finally:
        os.umask(old)
    assert mode(tmp_path / "a.json") == 0o644 and mode(tmp_path / "b.md") == 0o644
    assert json.loads((tmp_path / "a.json").read_text()) == {"x": 1}


def test_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "model.zip"
    target.write_bytes(b"old")

    def boom(tmp):
        tmp.write_bytes(b"half")
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        io.atomic_write(target, boom)
    assert target.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.zip"]


def test_remove_temporaries_finds_what_a_kill_leaves(tmp_path):
    leftover = io.temp_sibling(tmp_path / "train_state.json")
    leftover.write_text("{")
    (tmp_path / "keep.json").write_text("{}")
    assert io.remove_temporaries(tmp_path) == [leftover]
    assert [p.name for p in tmp_path.iterdir()] == ["keep.json"]


def test_staged_dir_replaces_the_whole_folder_or_nothing(tmp_path):
    out = tmp_path / "out"
    with io.staged_dir(out) as stage:
        (stage / "old_figure.png").write_text("old run")
    with pytest.raises(RuntimeError), io.staged_dir(out) as stage:
        (stage / "results.json").write_text("{}")
        raise RuntimeError("bad input")
    assert sorted(p.name for p in out.iterdir()) == [io.OUTPUT_MARKER, "old_figure.png"]
    with io.staged_dir(out) as stage:
        (stage / "results.json").write_text("{}")
    assert sorted(p.name for p in out.iterdir()) == [io.OUTPUT_MARKER, "results.json"]
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_staged_dir_never_replaces_a_folder_of_other_files(tmp_path):
    (tmp_path / "notes.txt").write_text("the user's own file")
    with pytest.raises(ValueError, match="no earlier run of this project wrote"), io.staged_dir(tmp_path):
        pass
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]
    empty = tmp_path / "empty"
    empty.mkdir()
    with io.staged_dir(empty) as stage:
        (stage / "a.json").write_text("{}")
    assert (empty / "a.json").is_file()


def test_output_location_errors_name_the_path(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ValueError, match="is a file"):
        io.ensure_writable_dir(f)
    with pytest.raises(ValueError, match="is a file"), io.staged_dir(f):
        pass


def test_read_json_file_names_the_file(tmp_path):
    bad = tmp_path / "latin.json"
    bad.write_bytes('{"a": "caf\xe9"}'.encode("latin-1"))
    with pytest.raises(ValueError, match="latin.json is not UTF-8"):
        io.read_json_file(bad, "episode file")
    with pytest.raises(ValueError, match="does not exist"):
        io.read_json_file(tmp_path / "missing.json", "episode file")
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(ValueError, match="broken.json is not valid JSON"):
        io.read_json_file(tmp_path / "broken.json", "layout file")
