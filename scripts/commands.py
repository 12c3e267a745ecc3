"""The installed ``hydracollab`` command: one entry point, a sub-command per script.

    hydracollab pareto --quick --out out/pareto      # = python scripts/pareto.py --quick --out out/pareto
    hydracollab train --total-frames 2000 --out runs/mine
    hydracollab --help                               # every sub-command and the script it runs

Each sub-command is its script's own ``main`` (the same ``check_args``, the same files), so
``python scripts/X.py`` and ``hydracollab X`` are one program. The wheel carries the scripts as the
``hydracollab_scripts`` package (``pyproject.toml``); the scripts import each other by their bare
names, so this folder goes first on ``sys.path`` before one is loaded.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: sub-command -> (script module in this folder, what it does)
COMMANDS: dict[str, tuple[str, str]] = {
    "pareto": ("pareto", "accuracy / bandwidth sweep of every policy: results.csv, tables.md, pareto.png"),
    "train": ("train", "train the CSA gate (torchrl MAPPO / IPPO) and optionally ship it"),
    "evaluate": ("evaluate", "one policy on a split: its AP and bytes"),
    "replay": ("replay", "draw a frame or a GIF of policies side by side"),
    "paper-tables": ("paper_tables", "the paper's tables and claims, each with its interval"),
    "link-table": ("link_table", "AP under packet loss, latency and pose noise"),
    "bench": ("bench", "speed ratios against raw highway-env and the single env"),
    "fuzz": ("fuzz", "random configs and actions against the env's invariants"),
    "headroom": ("headroom_study", "a privileged policy's headroom and the students that chase it"),
    "credit-study": ("credit_study", "per-frame and dataset credits against dataset-level AP"),
    "transfer-study": ("transfer_study", "headroom measured by transfer to another noise draw"),
    "joint-ceiling": ("joint_ceiling", "the shared channel's privileged joint ceiling"),
}


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = [f"  {name:<{width}}  {what} (scripts/{mod}.py)" for name, (mod, what) in COMMANDS.items()]
    return "usage: hydracollab COMMAND [ARGS...]   (hydracollab COMMAND --help: its arguments)\n\ncommands:\n" + (
        "\n".join(lines)
    )


def main(argv: list | None = None) -> None:
    """Run ``argv[0]``'s script with the rest of `argv` (default: the command line)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"hydracollab: unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        raise SystemExit(2)
    if str(HERE) not in sys.path:
        sys.path.insert(0, str(HERE))
    script = importlib.import_module(COMMANDS[name][0])
    sys.argv = [f"hydracollab {name}", *rest]  # argparse's prog in usage and errors
    raise SystemExit(script.main(rest))


if __name__ == "__main__":
    main()
