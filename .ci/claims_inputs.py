"""Whether the claims tier (``pytest -m claims``) must run: the hash of what its tests read.

The claims tier holds the suite's heavy claims, orderings, byte-identity reproductions and
300-example class tests. Its inputs are every file git tracks except those no test outcome reads
(:data:`NOT_READ`: prose, the changelog, this stamp). ``.ci/claims-verified.json`` records the
hash of those inputs at the last full pass of the tier (written only by ``bash .ci/claims`` after
the tier passed). ``.ci/run`` skips the tier when today's inputs hash to the recorded one, and
runs it otherwise (or always, with ``HYDRACOLLAB_CI_FULL=1``).

Not covered by the hash: the releases pip picks inside pyproject's ranges (the ranges are
covered); the full run (``HYDRACOLLAB_CI_FULL=1 bash .ci/run``) is the weekly check of those.

Usage: ``python .ci/claims_inputs.py`` prints the hash; ``--check`` exits 0 when the recorded
hash is today's (the tier may be skipped), 1 otherwise; ``--stamp PASSED SECONDS`` records it.
"""

from __future__ import annotations

import argparse
import datetime
import fnmatch
import hashlib
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
STAMP = ROOT / ".ci" / "claims-verified.json"
#: tracked files no claims test reads (glob patterns on the repository path)
NOT_READ = ("*.md", "CITATION.cff", "LICENSE", ".ci/claims-verified.json", ".gitignore")


def inputs() -> list:
    """The tracked files the claims tier reads, sorted (repository paths)."""
    out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    paths = [p for p in out.decode().split("\0") if p]
    return sorted(p for p in paths if not any(fnmatch.fnmatch(p, g) for g in NOT_READ))


def inputs_hash() -> str:
    """sha256 over every input's path and its bytes in the working tree (an uncommitted edit counts)."""
    h = hashlib.sha256()
    for p in inputs():
        f = ROOT / p
        h.update(p.encode() + b"\0")
        h.update(hashlib.sha256(f.read_bytes() if f.is_file() else b"<absent>").digest())
    return h.hexdigest()


def recorded() -> str | None:
    """The hash of the last verified pass (None: no stamp, or one that cannot be read)."""
    try:
        return json.loads(STAMP.read_text())["inputs_sha256"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def main(argv: list | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="exit 0 if the last verified pass is of today's inputs")
    ap.add_argument("--stamp", nargs=2, metavar=("PASSED", "SECONDS"), help="record a pass of the claims tier")
    args = ap.parse_args(argv)
    today = inputs_hash()
    if args.check:
        same = recorded() == today
        print(f"claims inputs {today[:12]}: " + ("verified by the recorded pass" if same else "not verified"))
        return 0 if same else 1
    if args.stamp:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
        stamp = {
            "inputs_sha256": today,
            "files": len(inputs()),
            "passed": int(args.stamp[0]),
            "seconds": round(float(args.stamp[1])),
            "head_when_run": commit,
            "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
        }
        tmp = STAMP.with_suffix(".tmp")
        tmp.write_text(json.dumps(stamp, indent=1) + "\n")
        os.replace(tmp, STAMP)
        print(f"recorded a pass of the claims tier on inputs {today[:12]} in {STAMP.relative_to(ROOT)}")
        return 0
    print(today)
    return 0


if __name__ == "__main__":
    sys.exit(main())
