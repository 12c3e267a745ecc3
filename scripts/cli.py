"""The scripts' one way to set any config value: repeatable ``--set section.key=value``.

    python scripts/evaluate.py --policy where2comm --set scene.weather=fog --set channel.mode=shared

Each item is parsed by :func:`hydracollab_env.config.parse_overrides` (JSON values, else the bare
string) and laid over the script's own overrides; the whole config is validated before any work,
so a mistyped key or a bad value stops the script with the config's error naming the key.
"""

from __future__ import annotations

import argparse

from hydracollab_env.config import ConfigError, make_config, merge_overrides, parse_overrides

SET_HELP = (
    "set any config value, repeatable: section.key=value (JSON values, e.g. scene.weather=fog, "
    "channel.mode=shared, channel.rate_mbps=6, comm.budget_bytes=null); checked before any work"
)


def add_set_argument(ap: argparse.ArgumentParser) -> None:
    """Give `ap` the repeatable ``--set`` option (``args.set``: the items, in order)."""
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help=SET_HELP)


def set_overrides(ap: argparse.ArgumentParser, items: list, scenarios, base: dict | None = None) -> dict:
    """`base` overrides with the ``--set`` `items` laid over them, checked on every preset of
    `scenarios` (a name or a list) -> the merged overrides; a bad item is ``ap.error`` (exit 2)."""
    try:
        over = merge_overrides(base or {}, parse_overrides(items))
        for scenario in [scenarios] if isinstance(scenarios, str) else scenarios:
            make_config(scenario, **over)
    except ConfigError as exc:
        ap.error(str(exc))
    return over
