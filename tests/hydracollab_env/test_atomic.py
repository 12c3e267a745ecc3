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


def test_a_dead_writers_temporary_is_swept_a_live_ones_kept_and_none_ends_in_the_targets_suffix(tmp_path):
    """Hardening IV, 18: a killed GIF write left ``ep.gif.tmp<PID>.gif`` behind for good."""
    import os
    import subprocess
    import sys

    from hydracollab_env.atomic import atomic_write, atomic_write_text

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    target = tmp_path / "ep.gif"
    stale = tmp_path / f"ep.gif.tmp{dead.pid}"
    stale.write_bytes(b"half a gif")
    live = tmp_path / f"ep.gif.tmp{os.getppid()}"  # a live process's (this one's parent)
    live.write_bytes(b"in progress")
    other = tmp_path / f"other.gif.tmp{dead.pid}"
    other.write_bytes(b"another target's")
    with atomic_write(target) as tmp:
        assert not tmp.name.endswith(".gif")
        tmp.write_bytes(b"GIF89a")
    assert target.read_bytes() == b"GIF89a" and not stale.exists() and live.exists() and other.exists()
    atomic_write_text(tmp_path / "other.gif", "x")
    assert not other.exists()
