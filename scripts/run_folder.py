"""A script's ``--out`` folder holds one run, written by one process at a time.

    claim(out, "pareto.py")   # before anything is read or written there
    record_run(out, meta)     # out/run.json: what was run; another run's folder stops the script

:func:`claim` takes the folder's lock (``out/.lock``: the holder's pid, host, script and start time),
held until the process exits. A second run into the same folder stops at once naming the holder, so
two runs never write one results file in turn (each exiting 0 with the other's rows lost). A lock
left by a process of this host that is no longer alive (killed, crashed) is taken over with a note;
one from another host (a shared folder on a cluster) cannot be checked, and the message says which
file to remove if that run is dead.
"""

from __future__ import annotations

import atexit
import json
import os
import socket
import sys
import time
from pathlib import Path

from cli import read_own

from hydracollab_env.atomic import atomic_write_text

LOCK = ".lock"
RUN = "run.json"


def holder_of(path: Path) -> dict | None:
    """The lock's holder (pid, host, script, started), or None where the file is unreadable or torn
    (a process killed between creating and writing it)."""
    try:
        got = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return got if isinstance(got, dict) and isinstance(got.get("pid"), int) else None


def alive(holder: dict) -> bool:
    """Whether the holder may still be running: on this host, whether its pid is; elsewhere, assumed."""
    if holder.get("host") != socket.gethostname():
        return True
    try:
        os.kill(holder["pid"], 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def claim(out: str | Path, script: str) -> Path:
    """Lock `out` (created if missing) for this process until it exits -> the lock's path; a SystemExit
    naming the holder where another live run holds it."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a regular file there, or under it; no permission
        raise SystemExit(f"--out {out}: cannot be this run's folder ({exc.strerror or exc})") from None
    path = out / LOCK
    me = {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "script": script,
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            holder = holder_of(path)
            if holder is not None and holder.get("pid") == os.getpid() and holder.get("host") == me["host"]:
                return path  # this process holds it already
            if holder is not None and alive(holder):
                raise SystemExit(
                    f"{out} is in use by {holder.get('script', '?')} (pid {holder['pid']} on {holder.get('host')}, "
                    f"since {holder.get('started', '?')}); wait for it or use another --out (if that run is dead, "
                    f"remove {path})"
                ) from None
            what = "a torn lock" if holder is None else f"the lock of a dead run (pid {holder['pid']})"
            print(f"{out}: taking over {what}", file=sys.stderr)
            path.unlink(missing_ok=True)
            continue
        with os.fdopen(fd, "w") as f:
            json.dump(me, f)
        atexit.register(release, path, me["pid"])
        return path
    raise SystemExit(f"{out}: could not take its lock {path} (another run keeps taking it)")


def release(path: Path, pid: int) -> None:
    """Remove the lock if `pid` (this process) still holds it."""
    holder = holder_of(path)
    if holder is not None and holder.get("pid") == pid and holder.get("host") == socket.gethostname():
        path.unlink(missing_ok=True)


def record_run(out: str | Path, meta: dict) -> Path:
    """Write what was run (`meta`, JSON-able) into ``out/run.json``, or stop, changing nothing, if the
    folder holds another run's (its run.json compared as JSON: a tuple and its list are one value; one
    that is not JSON stops the script naming it) -> the run.json path. One format for every script:
    sorted keys, indent 1."""
    path = Path(out) / RUN
    text = read_own(path)
    want = json.loads(json.dumps(meta))
    if text is not None:
        try:
            had = json.loads(text)
        except ValueError:
            raise SystemExit(
                f"{path}: not a run.json this script wrote (not JSON); remove it or use another --out"
            ) from None
        if had != want:
            raise SystemExit(f"{out} holds results of another run ({path}); use another --out or remove it")
    Path(out).mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(meta, indent=1, sort_keys=True) + "\n")
    return path
