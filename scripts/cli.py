"""The scripts' one way to set any config value: repeatable ``--set section.key=value``.

    python scripts/evaluate.py --policy where2comm --set scene.weather=fog --set channel.mode=shared

Each item is parsed by :func:`parse_overrides` (JSON values, else the bare
string) and laid over the script's own overrides; the whole config is validated before any work,
so a mistyped key or a bad value stops the script with the config's error naming the key.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import stat
from pathlib import Path

from hydracollab_env.bootstrap import MAX_DRAWS, N_DRAWS, PairedBootstrap
from hydracollab_env.config import ConfigError
from hydracollab_env.scenarios import PRESETS, make_config

SET_HELP = (
    "set any config value, repeatable: section.key=value (JSON values, e.g. scene.weather=fog, "
    "channel.mode=shared, channel.rate_mbps=6, comm.budget_bytes=null); checked before any work"
)


MAX_OWN_FILE = 256 * 2**20  # bytes: a script's own run.json / results.csv / metrics.csv is far smaller


def read_own(path: str | Path, binary: bool = False) -> str | bytes | None:
    """The text (``binary``: the bytes) of a file the script itself wrote in its --out folder (run.json,
    results.csv, metrics.csv, a student's .pt), or None where there is none. Anything else there (a
    FIFO, a device or a link to one, a folder, a file over MAX_OWN_FILE) stops the script naming it,
    before it could block or fill the memory."""
    path = Path(path)
    try:
        st = os.stat(path)  # follows links: a link to /dev/zero is a character device
    except FileNotFoundError:
        return None
    if not stat.S_ISREG(st.st_mode):
        raise SystemExit(f"{path}: not a regular file (a FIFO, device or folder); remove it or use another --out")
    if st.st_size > MAX_OWN_FILE:
        raise SystemExit(
            f"{path}: {st.st_size} bytes, more than this script ever writes; remove it or use another --out"
        )
    return path.read_bytes() if binary else path.read_text()


def read_rows(path: str | Path) -> list:
    """The rows of a CSV the script wrote (:func:`read_own`: a FIFO or device there stops it), [] if none."""
    text = read_own(path)
    return [] if text is None else list(csv.DictReader(io.StringIO(text, newline="")))


def add_set_argument(ap: argparse.ArgumentParser) -> None:
    """Give `ap` the repeatable ``--set`` option (``args.set``: the items, in order)."""
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help=SET_HELP)


class _NoProgress(argparse.Action):
    """``--no-progress``: TQDM_DISABLE=1 for this process, so every bar (the script's and the package's) is off."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, argparse.SUPPRESS, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        os.environ["TQDM_DISABLE"] = "1"


def add_progress_argument(ap: argparse.ArgumentParser) -> None:
    """Give `ap` ``--no-progress`` (no progress bars; the same as TQDM_DISABLE=1 in the environment)."""
    ap.add_argument("--no-progress", action=_NoProgress, help="no progress bars (the same as TQDM_DISABLE=1)")


def parse_overrides(items: list[str]) -> dict:
    """Command-line ``section.key=value`` items -> nested overrides for ``scenarios.make_config``:
    ``["scene.weather=fog", "channel.rate_mbps=6"]`` -> ``{"scene": {"weather": "fog"},
    "channel": {"rate_mbps": 6}}``. A value is read as JSON (numbers, ``true`` / ``false``, ``null``,
    lists, quoted strings), else taken as the bare string; the config then checks it by key. A later
    item for the same key wins; ``version=N`` sets the world version (``config.WORLD_VERSIONS``). An item
    without ``=`` or a dotted key (but ``version``) is a ConfigError naming it."""
    out: dict = {}
    for item in items:
        key, sep, raw = str(item).partition("=")
        parts = key.strip().split(".")
        if not sep or (len(parts) < 2 and parts != ["version"]) or not all(parts):
            raise ConfigError(f"--set {item!r}: expected section.key=value, e.g. scene.weather=fog")
        try:
            value = json.loads(raw)
        except ValueError:
            value = raw
        except RecursionError:
            raise ConfigError(f"--set {key}=...: the value is nested too deep") from None
        node = out
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set {item!r}: {part} was set to a value before; it is a section here")
        node[parts[-1]] = value
    return out


def merge_overrides(base: dict, extra: dict) -> dict:
    """`base` overrides with `extra`'s laid over them, section by section (a new dict; extra wins)."""
    out = dict(base)
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge_overrides(out[key], value)
        else:
            out[key] = value
    return out


#: ``--scenario``'s help: every script takes a registered name or a user's ``module:Class``
SCENARIO_HELP = "scenario: a registered name (" + ", ".join(PRESETS) + ", or one you registered) or module:Class"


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


def count(minimum: int = 1):
    """An argparse type: an integer >= `minimum` (a count of frames, episodes, steps), else a usage
    error (exit 2) naming the value and the range."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {value}")
        return value

    parse.__name__ = "count"  # argparse names the type in its messages
    return parse


MAX_SEED = 2**32 - 1  # numpy's and torch's seeds; a run adds its iteration / episode to it


def seed_value(text: str) -> int:
    """An argparse type for ``--seed``: an integer 0..MAX_SEED, else a usage error naming the value."""
    value = count(0)(text)
    if value > MAX_SEED:
        raise argparse.ArgumentTypeError(f"expected an integer 0..{MAX_SEED}, got {value}")
    return value


seed_value.__name__ = "seed"


def finite_at_least(minimum: float = 0.0):
    """An argparse type: a finite number >= `minimum` (a weight, a probability's numerator), else a usage error."""
    import math

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a finite number >= {minimum:g}, got {text!r}") from None
        if not math.isfinite(value) or value < minimum:
            raise argparse.ArgumentTypeError(f"expected a finite number >= {minimum:g}, got {text}")
        return value

    parse.__name__ = "number"
    return parse


def run_name(prefix: str, value: float) -> str:
    """A run folder's name for one value (``gamma_1``, ``gamma_0.1234567``): ``:g`` where it names the value
    exactly, else the value's shortest round-tripping repr, so two different values never share a folder."""
    short = f"{value:g}"
    return f"{prefix}_{short if float(short) == value else repr(float(value))}"


def refuse_owned(ap: argparse.ArgumentParser, items: list, owned: dict) -> None:
    """A usage error (exit 2) for a ``--set`` item whose key a flag of the script owns (`owned`: key ->
    flag): the flag names the run's folder and labels, so a --set of the same key would run one thing
    and report another."""
    for item in items:
        key = item.split("=", 1)[0].strip()
        if key in owned:
            ap.error(f"--set {key}: this script sets it with {owned[key]}; use that flag")


def add_bootstrap_argument(ap: argparse.ArgumentParser) -> None:
    """Give `ap` ``--bootstrap N``: the paired bootstrap's resamples (1..MAX_DRAWS)."""
    ap.add_argument(
        "--bootstrap",
        type=int,
        default=N_DRAWS,
        metavar="N",
        help=f"resamples of the paired bootstrap over test episodes (default {N_DRAWS}; a fixed seed; at most "
        f"{MAX_DRAWS}: more move an interval's ends by far less than its width, and each draw costs memory)",
    )


def bootstrap_of(ap: argparse.ArgumentParser, n: int) -> PairedBootstrap:
    """The paired bootstrap of ``--bootstrap n``; a usage error outside 1..MAX_DRAWS."""
    if not 1 <= n <= MAX_DRAWS:
        ap.error(f"--bootstrap: expected a count in [1, {MAX_DRAWS}], got {n}")
    return PairedBootstrap(n_draws=n)
