"""A run folder is written by one process at a time (hardening IV, 2): the second run stops naming the
holder, a dead holder's lock is taken over, and a run's lock goes when it exits."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))

from run_folder import LOCK, claim, holder_of, record_run  # noqa: E402

HOLD = (
    "import sys, time; sys.path.insert(0, 'scripts'); from run_folder import claim; claim(sys.argv[1], 'holder.py'); "
)


def hold(out: Path, seconds: float = 60.0) -> subprocess.Popen:
    """Another process that claims `out` and keeps it for `seconds`."""
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLD + f"print('held', flush=True); time.sleep({seconds})", str(out)],
        cwd=ROOT, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_run_stops_naming_the_holder_and_takes_the_folder_once_it_is_gone(tmp_path):
    out = tmp_path / "run"
    proc = hold(out)
    try:
        holder = holder_of(out / LOCK)
        assert holder["pid"] == proc.pid and holder["script"] == "holder.py"
        with pytest.raises(SystemExit, match=rf"in use by holder.py \(pid {proc.pid} on {socket.gethostname()}"):
            claim(out, "pareto.py")
        assert holder_of(out / LOCK)["pid"] == proc.pid  # the refusal left the holder's lock alone
    finally:
        proc.kill()
        proc.wait()
    assert claim(out, "pareto.py") == out / LOCK  # killed: its lock is stale, taken over
    assert holder_of(out / LOCK)["pid"] != proc.pid
    assert claim(out, "pareto.py") == out / LOCK  # this process holds it already: a second claim is fine


def test_a_run_that_exits_leaves_no_lock_and_a_torn_one_is_taken_over(tmp_path):
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-c", HOLD + "print('ok')", str(out)], cwd=ROOT, capture_output=True)
    assert done.returncode == 0 and not (out / LOCK).exists()
    (out / LOCK).write_text('{"pid": ')  # a process killed between creating the lock and writing it
    again = subprocess.run(
        [sys.executable, "-c", HOLD + "print('held')", str(out)], cwd=ROOT, capture_output=True, text=True
    )
    assert again.returncode == 0 and again.stdout.strip() == "held" and "taking over a torn lock" in again.stderr
    assert not (out / LOCK).exists()


def test_a_lock_from_another_host_is_never_taken_over(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / LOCK).write_text(json.dumps({"pid": 1, "host": "elsewhere", "script": "train.py", "started": "then"}))
    with pytest.raises(SystemExit, match=r"on elsewhere.*remove .*\.lock"):
        claim(out, "pareto.py")


def test_a_dead_pid_on_this_host_is_stale(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    out = tmp_path / "run"
    out.mkdir()
    (out / LOCK).write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname(), "script": "x", "started": "t"}))
    time.sleep(0.05)
    assert claim(out, "pareto.py") == out / LOCK


def test_an_out_that_is_a_file_is_refused_by_name(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(SystemExit, match="cannot be this run's folder"):
        claim(f, "pareto.py")
    with pytest.raises(SystemExit, match="cannot be this run's folder"):
        claim(f / "below", "pareto.py")


def test_record_run_writes_what_was_run_and_refuses_another_runs_folder_changing_nothing(tmp_path):
    out = tmp_path / "run"
    path = record_run(out, {"b": (1, 2), "a": "x"})
    assert path == out / "run.json" and json.loads(path.read_text()) == {"a": "x", "b": [1, 2]}
    assert path.read_text() == json.dumps({"a": "x", "b": [1, 2]}, indent=1, sort_keys=True) + "\n"
    record_run(out, {"a": "x", "b": [1, 2]})  # the same run (a tuple is its list): resumed
    before = path.read_bytes()
    with pytest.raises(SystemExit, match="holds results of another run"):
        record_run(out, {"a": "y", "b": [1, 2]})
    assert path.read_bytes() == before
    path.write_text("{not json")
    with pytest.raises(SystemExit, match="not JSON"):
        record_run(out, {"a": "x"})
    assert path.read_text() == "{not json"
