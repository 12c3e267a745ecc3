"""Run independent tasks (sweep points, paper-table jobs, gates of a gamma family) here or on Ray.

``run_tasks(fn, tasks, ray, desc, on_result)`` calls ``fn(task)`` for every task and hands each
result to ``on_result(task, result)`` in the driver, one tqdm bar over completed tasks. With
``ray=None`` it runs them in order in this process; with ``ray="local"`` it starts an
in-process Ray with this machine's cores, with ``"auto"`` or an address it joins a running
cluster (``ray start --head`` on one machine, ``ray start --address=HEAD:6379`` on the others).
On Ray every task is one remote call, retried up to ``RETRIES`` times if it raises or its
worker dies, and results come back in completion order; the driver alone writes the output
files (so a killed run resumes from them exactly as a serial one does).

Workers read the scene banks from the shared cache folder (``HYDRACOLLAB_CACHE``, passed to
them): a bank is built once, atomically, by whoever needs it first, and is a few hundred MB, so
shipping it through the object store to every task would cost more than reading it from disk.
On a cluster the cache folder must be a shared filesystem (or each node builds its own copy,
the same bytes: banks are deterministic) and the checkout must be at the same path on every
node with the package installed (``pip install -e ".[ray]"``).

Ray is the optional extra ``ray`` (``pip install -e ".[ray]"``); nothing imports it without
``--ray``.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable
from pathlib import Path

from hydracollab_env.atomic import atomic_write_csv
from hydracollab_env.progress import progress_bar

RETRIES = 3  # re-runs of a task whose call raised or whose worker died
HERE = Path(__file__).resolve().parent  # the scripts (a checkout's scripts/ or the installed hydracollab_scripts)
ROOT = HERE.parent
RAY_HELP = "local (an in-process Ray with this machine's cores), auto (the running cluster) or a cluster HOST:PORT or ray://HOST:PORT"


def ray_address(text: str) -> str:
    """An argparse type for ``--ray``: ``local``, ``auto``, ``HOST:PORT`` or ``ray://HOST:PORT`` (a port
    in 1..65535), or "" (not on Ray), else a usage error (exit 2) naming the value and the forms."""
    if text == "":
        return text
    body = text[len("ray://") :] if text.startswith("ray://") else text
    host, sep, port = body.rpartition(":")
    if text in ("local", "auto") or (sep and host and port.isdigit() and 1 <= int(port) <= 65535):
        return text
    raise argparse.ArgumentTypeError(f"expected local, auto, HOST:PORT or ray://HOST:PORT, got {text!r}")


ray_address.__name__ = "address"  # argparse names the type in its messages


def import_ray():
    """The ray module, or a SystemExit naming the extra to install."""
    try:
        import ray
    except ImportError:
        raise SystemExit('--ray needs the optional extra "ray": pip install -e ".[ray]"') from None
    return ray


def start_ray(address: str):
    """Start (``local``) or join (``auto`` / an address) Ray; workers get this checkout's scripts and
    package on their path and this process's scene-bank cache folder."""
    ray = import_ray()
    paths = [str(HERE), str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    env_vars = {"PYTHONPATH": os.pathsep.join(paths)}
    if "HYDRACOLLAB_CACHE" in os.environ:
        env_vars["HYDRACOLLAB_CACHE"] = os.environ["HYDRACOLLAB_CACHE"]
    env_vars["MPLBACKEND"] = "Agg"
    kwargs = {"runtime_env": {"env_vars": env_vars}, "include_dashboard": False, "log_to_driver": False}
    if address != "local":
        check_reachable(address)
    try:
        if address == "local":
            ray.init(num_cpus=os.cpu_count() or 1, **kwargs)
        else:
            ray.init(address=address, **kwargs)
    except Exception as exc:  # Ray raises ConnectionError, RuntimeError, ValueError, ... by version
        raise SystemExit(f"--ray {address}: Ray could not start or join ({exc.__class__.__name__}: {exc})") from None
    return ray


def check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """A SystemExit naming `address` when it is [ray://]HOST:PORT and nothing answers there within
    `timeout_s` (Ray's own connect retries for minutes); ``auto`` is left to Ray."""
    import socket

    body = address[len("ray://") :] if address.startswith("ray://") else address
    host, sep, port = body.rpartition(":")
    if address == "auto" or not sep or not port.isdigit():
        return
    try:
        with socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise SystemExit(
            f"--ray {address}: no Ray cluster answers there ({exc.__class__.__name__}: {exc}); start one with "
            "`ray start --head` or pass --ray local"
        ) from None


def row_writer(rows: list, rank: Callable, path: Path, columns: list) -> Callable:
    """An ``on_result(task, row)`` that adds `row` to `rows`, keeps them in the serial order
    (``rank(row)``: a row's place in the task list) and rewrites `path` atomically."""

    def keep(task, row: dict) -> None:
        rows.append(row)
        rows.sort(key=rank)
        atomic_write_csv(path, rows, columns)

    return keep


def run_tasks(fn: Callable, tasks: list, ray: str | None, desc: str, on_result: Callable) -> None:
    """``on_result(task, fn(task))`` for every task: in order here, or on Ray (see the module doc)."""
    if not tasks:
        return
    if ray is None:
        for task in progress_bar(tasks, desc=desc):
            on_result(task, fn(task))
        return
    r = start_ray(ray)
    try:
        remote = r.remote(fn).options(max_retries=RETRIES, retry_exceptions=True)
        pending = {remote.remote(task): task for task in tasks}
        with progress_bar(total=len(tasks), desc=f"{desc} (ray)") as bar:
            while pending:
                ready, _ = r.wait(list(pending), num_returns=1)
                for ref in ready:
                    on_result(pending.pop(ref), r.get(ref))
                    bar.update()
    finally:
        r.shutdown()
