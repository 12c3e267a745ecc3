"""Atomic writes: a reader sees the old file or the whole new one, and no temporary is left."""

import csv

import pytest

from hydracollab_env.atomic import atomic_write, atomic_write_csv, atomic_write_text


def test_a_write_replaces_the_file_whole_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "sub" / "rows.csv"
    atomic_write_csv(path, [{"a": 1, "b": "x"}, {"a": 2, "b": "y"}], ["a", "b"])
    assert list(csv.DictReader(path.open())) == [{"a": "1", "b": "x"}, {"a": "2", "b": "y"}]
    atomic_write_text(path, "new\n")
    assert path.read_text() == "new\n"
    assert sorted(p.name for p in path.parent.iterdir()) == ["rows.csv"]


def test_a_failed_write_keeps_the_old_file_and_removes_its_temporary(tmp_path):
    path = tmp_path / "table.md"
    path.write_text("old\n")
    with pytest.raises(RuntimeError, match="disk"):
        with atomic_write(path) as tmp:
            tmp.write_text("half a ta")
            raise RuntimeError("disk full")
    assert path.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table.md"]


def test_the_temporary_keeps_the_suffix_a_writer_needs(tmp_path):
    with atomic_write(tmp_path / "bank.npz", suffix=".npz") as tmp:
        assert tmp.name.endswith(".npz") and tmp.parent == tmp_path and tmp != tmp_path / "bank.npz"
        tmp.write_bytes(b"x")
    assert (tmp_path / "bank.npz").read_bytes() == b"x"
