"""Atomic file writes: a reader sees the old file or the whole new one, never a half-written file.

Every writer of the project (scene banks, checkpoints, CSV rows, tables, plots) goes through
:func:`atomic_write`: write to a temporary sibling, flush it to disk, ``os.replace`` it over the
target. The temporary name carries the process id, so concurrent writers never share one.
"""

from __future__ import annotations

import csv
import glob
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_write(path: str | Path, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside `path`; on a clean exit it replaces `path`, on an error it is removed.

    `suffix` ends the temporary name, for writers that pick the format by extension
    (``".npz"`` for ``np.savez``, ``".png"`` for ``savefig``). Missing parent folders are made.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale(path)
    tmp = path.with_name(f"{path.name}.tmp{os.getpid()}{suffix}")
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def sweep_stale(path: Path) -> None:
    """Remove the temporaries of `path` (``<name>.tmp<pid>...``) left by a process that is gone (killed
    mid-write); a live process's own are left alone."""
    for old in path.parent.glob(f"{glob.escape(path.name)}.tmp*"):
        pid = old.name[len(path.name) + 4 :].split(".")[0]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            old.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write `text` (UTF-8) to `path` atomically."""
    with atomic_write(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def atomic_write_csv(path: str | Path, rows: list[dict], columns: list[str]) -> None:
    """Write dict `rows` under a header of `columns` to `path` atomically (the whole file each time)."""
    with atomic_write(path) as tmp, tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
