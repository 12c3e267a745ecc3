#!/usr/bin/env python
"""Write the environment's spec page (docs/spec.md) from the code that defines it.

    python scripts/spec_page.py                  # regenerate docs/spec.md
    python scripts/spec_page.py --check          # exit 1 if docs/spec.md is not what the code gives

Every observation key, action, reward term and info key comes from its one owner:
``decision/layout.py`` (the observation space and
:data:`~hydracollab_env.decision.layout.OBSERVATION_DOCS`), ``decision/options.py`` (the compact
action), ``reward/scoring.py`` (:data:`~hydracollab_env.reward.scoring.INFO_DOCS`,
:data:`~hydracollab_env.reward.scoring.INFO_WHEN`, the info keys and shapes) and each preset's
config; nothing is typed twice.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from gymnasium import spaces

from hydracollab_env import GYMNASIUM_IDS, id_version
from hydracollab_env.atomic import atomic_write
from hydracollab_env.config import WORLD_VERSION_NOTES, WORLD_VERSIONS
from hydracollab_env.decision import layout
from hydracollab_env.decision.options import (
    OPTION_SETS,
    joint_action_space,
    n_options,
    option_action_space,
    option_names,
)
from hydracollab_env.reward import scoring
from hydracollab_env.scenarios import PRESETS, make_config

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "spec.md"

#: the configs whose keys the page documents: every optional observation and info key is on in one
FEATURES = {
    "independent": {
        "channel": {"mode": "independent", "latency_frames": 1, "loss": 0.1},
        "comm": {"sensor_info": True, "free_space": True},
    },
    "peer credit, K slots": {
        "channel": {"mode": "independent"},
        "reward": {"peer_credit": True},
        "comm": {"max_peers": 6},
    },
    "shared, option credit": {"channel": {"mode": "shared"}, "reward": {"option_credit": True}},
}


def documented_configs(scenario: str) -> list:
    """The configs of :data:`FEATURES` for `scenario` (every optional key is on in one of them)."""
    return [make_config(scenario, **over) for over in FEATURES.values()]


def observation_keys(scenario: str) -> set:
    """Every observation key any documented config of `scenario` has."""
    return {k for cfg in documented_configs(scenario) for k in layout.observation_keys(cfg)}


def info_keys(scenario: str) -> set:
    """Every info key any documented config of `scenario` has."""
    return {k for cfg in documented_configs(scenario) for k in scoring.info_keys(cfg)}


def space_text(space: spaces.Space) -> str:
    """A space as `Box[lo, hi] (shape) dtype`, `MultiBinary (n,)`, `MultiDiscrete (shape) < n` or `Discrete(n)`."""
    if isinstance(space, spaces.Box):
        return f"Box[{float(space.low.min()):g}, {float(space.high.max()):g}] {space.shape} {space.dtype}"
    if isinstance(space, spaces.MultiBinary):
        return f"MultiBinary {tuple(int(n) for n in np.atleast_1d(space.n))}"
    if isinstance(space, spaces.MultiDiscrete):
        return f"MultiDiscrete {space.shape} < {int(space.nvec.max())}"
    if isinstance(space, spaces.Discrete):
        return f"Discrete({int(space.n):,})"
    return type(space).__name__


def table(header: list, rows: list) -> list:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return out + ["| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |" for row in rows]


#: every argument of the env constructors (``HydraCollabEnv``, ``EgoEnv`` and the Gymnasium ids' ``ego_env``);
#: the page fails to build if a constructor gains one without a line here
ARGUMENT_DOCS = {
    "scenario": "the preset (a Gymnasium id carries its own)",
    "actions": '"cells" (the paper\'s action, the default), "options" (one option per peer slot) or "joint" '
    "(one Discrete index over all slots' options)",
    "flat": 'True: a Box observation and a flat action; "action": the Dict observation with the flat action '
    "(PettingZoo env; the Gymnasium ids take True / False)",
    "max_cycles": "frames per episode (default: the preset's `episode.max_cycles`)",
    "render_mode": '"human" or "rgb_array" (PettingZoo), "rgb_array" (Gymnasium)',
    "config": "a whole `Config` (e.g. a `dataclasses.replace` of `make_config(...)`), checked as overrides are; "
    "instead of overrides",
    "overrides": 'any config section as a dict, e.g. `scene={"split": "test"}`, `channel={"mode": "shared"}`',
    "ego": "Gymnasium: the agent the env acts for (default: drawn per episode)",
    "others": "Gymnasium: the registry policy every other agent follows (default `where2comm`)",
    "others_params": "Gymnasium: that policy's parameters (a dict)",
}


def constructor_arguments() -> list:
    """The documented constructors' arguments, in order, each once (a ``**kwargs`` as ``overrides``)."""
    import inspect

    from baselines.gymnasium_envs import ego_env
    from hydracollab_env.envs.gymnasium_env import EgoEnv
    from hydracollab_env.envs.pettingzoo_env import HydraCollabEnv

    out = []
    for fn in (HydraCollabEnv.__init__, EgoEnv.__init__, ego_env):
        for name, prm in inspect.signature(fn).parameters.items():
            name = "overrides" if prm.kind is prm.VAR_KEYWORD else name
            if name not in ("self", "id_scenario", "kwargs") and name not in out:
                out.append(name)
    missing = [n for n in out if n not in ARGUMENT_DOCS]
    if missing:
        raise SystemExit(f"spec_page: constructor argument(s) {missing} have no line in ARGUMENT_DOCS")
    return out


def page() -> str:
    """The spec page's markdown."""
    presets = list(PRESETS)
    base = {p: make_config(p) for p in presets}
    full = {
        p: {k: v for cfg in documented_configs(p) for k, v in layout.observation_space(cfg).items()} for p in presets
    }
    lines = [
        "# Environment spec",
        "",
        "<!-- generated by `python scripts/spec_page.py` from decision/layout.py, decision/options.py,",
        "reward/scoring.py and the presets; do not edit by hand -->",
        "",
        "Generated by `python scripts/spec_page.py` from the code that defines each key "
        "(`decision/layout.py`'s `OBSERVATION_DOCS`, `decision/options.py`, `reward/scoring.py`'s "
        "`INFO_DOCS`) and the presets; a test checks that this page is what the code gives.",
        "",
        "Per agent and frame. A = agents, P = peer slots: A − 1 (every other agent, in `possible_agents` "
        "order) or, with `comm.max_peers = K`, K (the agent's K nearest in comm range this frame, nearest "
        "first; `peer_identity` says who; an empty slot is never live), T = feature types (in "
        "`Config.feature_types` order), H x W = the BEV grid (world-axis "
        "aligned, x along the road), S = sensors, O = options of `reward.option_set`.",
        "",
        "## Presets",
        "",
    ]
    rows = []
    for p, cfg in base.items():
        a, (pp, t, h, w) = len(cfg.agents.names), layout.dims(cfg)
        opts = ", ".join(f"{s} {n_options(s, t)}" for s in OPTION_SETS)
        rows.append(
            [f"`{p}`", a, pp, f"{t}: " + ", ".join(cfg.feature_types), f"{h} x {w} at {cfg.bev.cell_m:g} m",
             cfg.episode.max_cycles, opts, cfg.headline_metric]
        )  # fmt: skip
    lines += table(["preset", "A", "P", "T: types", "grid H x W", "frames", "O", "headline metric"], rows)
    lines += ["", "## Creating an env", ""]
    rows = []
    for p in presets:
        gid = next(g for g, sc in GYMNASIUM_IDS.items() if sc == p and id_version(g) == 1)
        rows.append([f"`{p}`", f'`hc.parallel_env("{p}")`, `hc.env("{p}")`', f'`gymnasium.make("{gid}")`',
                     f'`hc.vector_env("{p}", num_envs=B)`, `hc.torchrl_env("{p}", num_envs=B)`'])  # fmt: skip
    lines += table(["preset", "PettingZoo", "Gymnasium (one ego)", "batched"], rows)
    lines += [
        "",
        "After `import hydracollab_env as hc` (which registers the Gymnasium ids); "
        "`gymnasium.make_vec(id, num_envs=B)` gives B scenes of the batched core.",
        "",
        "## Arguments",
        "",
    ]
    lines += table(["argument", "meaning"], [[f"`{a}`", ARGUMENT_DOCS[a]] for a in constructor_arguments()])
    lines += [
        "",
        "## Starting state",
        "",
        "`reset(seed=s)` draws an episode of the configured split (`scene.split`; replay: the scene bank, "
        "live: its seed pool) from a generator seeded with `s` and returns its first frame; "
        '`reset(seed=s, options={"episode": k})` starts episode k of the split (0 .. the bank\'s size − 1). '
        "The same seed gives the same frames, observations, rewards and bytes, live, replayed or batched "
        "(a batched env's sub-env b is seeded `s + b`). Without a seed every generator carries on.",
    ]
    lines += ["", "## Observation", "", "A `Dict`; the space of each key on each preset:", ""]
    rows = []
    present = observation_keys(presets[0])  # the documented configs built once, not once a key
    for key in (k for k in layout.OBSERVATION_DOCS if k in present):
        when, what = layout.OBSERVATION_DOCS[key]
        rows.append([f"`{key}`", when, *(space_text(full[p][key]) for p in presets), what])
    lines += table(["key", "present when", *presets, "meaning"], rows)
    k_shown = FEATURES["peer credit, K slots"]["comm"]["max_peers"]
    lines += [
        "",
        f"A key present only with `comm.max_peers` is shown at K = {k_shown} (its P is K on every preset); "
        "the other keys at each preset's own P = A − 1.",
        "",
        "`flat=True` flattens the keys in this order into one `Box` "
        "(`layout.flat_observation_space`); `env.state()` is PettingZoo's global state, every agent's "
        "`own` maps stacked, `(A * T, H, W)` float32.",
        "",
        "## Action",
        "",
        '`actions="cells"` (the default, the paper\'s action): a `Dict` of',
        "",
        "- `request`: which types the agent asks each peer slot for, peer-major (index `p * T + t`);",
        "- `regions`: each BEV cell's code per peer slot, 0 nothing, 1 late boxes, 2 intermediate features.",
        "",
    ]
    rows = [[f"`{k}`", *(space_text(layout.action_space(base[p])[k]) for p in presets)] for k in ("request", "regions")]
    rows.append(['flat (`flat=True` or `"action"`)', *(space_text(layout.flat_action_space(base[p])) for p in presets)])
    lines += table(["key", *presets], rows)
    lines += [
        "",
        '`actions="options"`: one option per peer slot, `MultiDiscrete([O] * P)`, turned into the '
        "request and cells above by `decision/options.slot_actions`:",
        "",
    ]
    rows = []
    for s in OPTION_SETS:
        for p in presets:
            cfg = make_config(p, reward={"option_set": s})
            every = [f"{i} {n}" for i, n in enumerate(option_names(s, cfg.feature_types))]
            if len(every) > 20:  # the span set: its pattern (decision/options.py), not every name
                every = every[:3] + [f"... ({len(every)} in all; `option_names`)"] + every[-3:]
            names = ", ".join(every)
            rows.append([f"`{s}`", p, space_text(option_action_space(cfg)), names])
    lines += table(["option set", "preset", "space", "options"], rows)
    lines += [
        "",
        '`actions="joint"`: the same choice as one `Discrete(O^P)` per agent, slot p\'s option the '
        "index's p-th digit in base O (`decision/options.joint_to_options`):",
        "",
    ]
    rows = []
    for s in OPTION_SETS:
        cells = []
        for p in presets:
            try:
                cells.append(space_text(joint_action_space(make_config(p, reward={"option_set": s}))))
            except ValueError:
                cells.append("(does not fit an int64)")
        rows.append([f"`{s}`", *cells])
    lines += table(["option set", *presets], rows)
    lines += [
        "",
        "## Reward",
        "",
        "reward = `reward_ap` + `reward_baseline` + `reward_bytes` (+ `reward_<name>` for each term of a user's in "
        "`reward.terms`: `hydracollab_env/reward/terms.py`), each in `info`:",
        "",
    ]
    lines += [f"- `{k}`: {scoring.INFO_DOCS[k]}" for k in ("reward_ap", "reward_baseline", "reward_bytes")]
    gammas = ", ".join(f"{p} γ {c.reward.gamma:g}, byte_scale {c.reward.byte_scale:g}" for p, c in base.items())
    lines += [
        "",
        f"Defaults: {gammas}. The episode is truncated after `episode.max_cycles` frames (the presets' "
        "`frames` above) and never terminates.",
        "",
        "## Info",
        "",
        "Per agent (reset included, zeros there); floats unless a shape is given:",
        "",
    ]
    present = info_keys(presets[0])
    keys = [k for k in scoring.INFO_DOCS if k in present]
    lines += table(
        ["key", "present when", "shape", "meaning"],
        [[f"`{k}`", *scoring.INFO_WHEN[k], scoring.INFO_DOCS[k]] for k in keys],
    )
    lines += ["", "## Versions", "", "Each world version is the presets with its overrides laid over them "
              "(`config.WORLD_VERSIONS`; `make_config(preset, version=N)`); every older version keeps its own "
              "numbers byte for byte.", ""]  # fmt: skip
    rows = []
    for v, over in WORLD_VERSIONS.items():
        ids = ", ".join(f"`{g}`" for g, sc in GYMNASIUM_IDS.items() if sc in PRESETS and id_version(g) == v)
        knobs = ", ".join(f"`{k}` = {val}" for k, val in dotted(over)) or "(the presets as they are)"
        rows.append([v, f"`hydracollab_v{v}`", ids, knobs, WORLD_VERSION_NOTES[v]])
    lines += table(["version", "module", "Gymnasium ids", "overrides", "what changed"], rows)
    return "\n".join(lines) + "\n"


def dotted(over: dict, path: str = "") -> list:
    """(dotted key, value) of nested overrides, in order."""
    out = []
    for k, v in over.items():
        out += dotted(v, f"{path}{k}.") if isinstance(v, dict) else [(f"{path}{k}", v)]
    return out


def same_as(path: Path, text: str) -> bool:
    """Whether the file at `path` holds exactly `text` (UTF-8), reading at most its size plus one byte: a
    file of another size, not a regular file, or not UTF-8 is not the page."""
    want = text.encode()
    try:
        if not path.is_file() or path.stat().st_size != len(want):
            return False
        with path.open("rb") as f:
            return f.read(len(want) + 1) == want
    except OSError:
        return False


def main(argv: list | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="exit 1 if the page differs from what the code gives")
    ap.add_argument("--out", default=str(PAGE), help="the page to write (a .md file)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    if not args.out.strip() or out.suffix != ".md" or out.is_dir():
        ap.error(f"--out {args.out!r}: expected a .md file path")
    text = page()
    if args.check:
        same = same_as(out, text)
        print(f"{args.out}: {'up to date' if same else 'stale: run python scripts/spec_page.py'}")
        sys.exit(0 if same else 1)
    if not out.parent.is_dir():
        ap.error(f"--out {args.out}: its folder {out.parent} does not exist")
    with atomic_write(args.out, suffix=".md") as tmp:
        Path(tmp).write_text(text)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
