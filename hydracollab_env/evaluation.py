"""Run a policy over a split's episodes: dataset-level AP, bytes, gate selection rates.

Every policy is compared on identical replayed frames (episodes 0..n-1 of the
split), as methods are compared on one dataset.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .bootstrap import EpisodeFrames
from .config import HEADLINE_METRICS, agent_kind
from .decision.layout import peer_mask
from .reward.metrics import APAccumulator, comm_log2, named_aps, thresholds_of
from .world.weather import episode_weather


def replay_overrides(split: str, max_cycles: int | None = None, bank_episodes: int | None = None) -> dict:
    """Config overrides (``make_config`` sections) replaying `split`, with shorter
    episodes and smaller banks for tiny runs where given (0 / None: the preset's)."""
    over: dict = {"scene": {"mode": "replay", "split": split}}
    if max_cycles:
        over["episode"] = {"max_cycles": max_cycles}
    if bank_episodes:
        over["scene"]["bank_episodes"] = {"train": bank_episodes, "test": bank_episodes}
    return over


@dataclass
class EvalResult:
    ap: dict  # threshold (IoU, or centre distance in m) -> dataset-level AP (all agents' frames pooled)
    bytes_per_frame: float  # mean delivered bytes per receiver per frame
    comm_log2: float  # log2 of bytes_per_frame (the paper's "Comm (log2)")
    selection: dict  # feature type -> share of (receiver, live peer, frame) slots requesting it
    frames: int  # env frames evaluated
    agent_frames: int  # receiver-frames pooled into the AP
    reward: float = 0.0  # mean reward per agent per frame
    metric: str = "iou"  # "iou" | "distance" (config.metric)
    extra: dict = field(default_factory=dict)
    per_agent: dict = field(default_factory=dict)  # agent -> {"ap": {threshold: AP}, "bytes_per_frame": float}
    decisions: dict = field(default_factory=dict)  # per (frame, receiver, live slot): see :func:`decision_context`
    air_bytes_per_frame: float | None = None  # shared channel: mean bytes all senders put on the air per frame
    episode_frames: EpisodeFrames | None = None  # the pooled frames by episode, for paired intervals (bootstrap.py)

    def selection_by(self, key: str) -> dict:
        """Share of each option (``decisions["option"]``: the requested types joined by "+", or
        "nothing") among the live-slot decisions of each value of ``decisions[key]`` (e.g.
        "weather", "distance_band", "peer_kind")."""
        d = self.decisions
        out: dict = {}
        for v in dict.fromkeys(d.get(key, [])):
            mine = [o for o, x in zip(d["option"], d[key]) if x == v]
            out[v] = {o: mine.count(o) / len(mine) for o in sorted(set(mine))}
        return out

    @property
    def named(self) -> dict:
        """APs by column name: ``ap@0.3 ..`` or ``ap@0.5m .. ap@4m, map``."""
        return named_aps(self.ap, self.metric)

    @property
    def headline(self) -> float:
        """AP@0.7 (IoU scenarios) or mAP (distance): ``config.HEADLINE_METRICS``."""
        return self.named[HEADLINE_METRICS[self.metric]]


DISTANCE_BANDS = (30.0, 60.0)  # m: the peer distance bands of the selection tables (< 30, 30-60, >= 60)


def distance_band(d: float) -> str:
    lo, hi = DISTANCE_BANDS
    return f"<{lo:g} m" if d < lo else f"{lo:g}-{hi:g} m" if d < hi else f">={hi:g} m"


def decision_context(env, state, agent: int, request: np.ndarray, live: np.ndarray) -> list:
    """One row per live slot of receiver `agent` (index) in the frame of `state` (the env's FrameState
    it acted on): (weather, receiver kind, peer kind, distance band, option), option = the requested
    types (request (P, T) bool) joined by "+" or "nothing"; kinds are the agent names' prefixes."""
    u = env.unwrapped
    types = u.config.feature_types
    weather = episode_weather(u.config.scene, state.frame.episode_seed)
    pose = state.frame.agent_pose
    rows = []
    for p in np.nonzero(live)[0]:
        j = state.geometry.slots[agent][p]
        d = float(np.hypot(*(pose[agent, :2] - pose[j, :2])))
        option = "+".join(t for t, r in zip(types, request[p]) if r) or "nothing"
        kind = agent_kind(u.possible_agents[j])
        rows.append((weather, agent_kind(u.possible_agents[agent]), kind, distance_band(d), option))
    return rows


def episode_frames(acc: APAccumulator, episode_of: list, n_bytes: list, weathers: list, metric: str) -> EpisodeFrames:
    """The accumulator's pooled receiver-frames with each one's episode (position in the run), bytes
    and the episodes' weathers (the bootstrap's strata)."""
    scores, tp, sizes, frame_gt = acc.pooled()
    out = EpisodeFrames(
        scores=scores,
        tp=tp,
        pred_episode=np.repeat(np.asarray(episode_of, dtype=np.int64), sizes),
        frame_episode=np.asarray(episode_of, dtype=np.int64),
        frame_gt=frame_gt,
        frame_bytes=np.asarray(n_bytes, dtype=np.float64),
        strata=tuple(weathers),
        metric=metric,
    )
    out.validate()
    return out


def evaluate(
    env,
    policy,
    episodes: int | list,
    progress: bool = False,
    desc: str = "",
    receivers: list | None = None,
    on_step: Callable | None = None,
) -> EvalResult:
    """Run `policy` on the given episodes (count or indices) of the env's split.

    AP, bytes and rewards pool every agent's frames, or only those of `receivers`
    (agent names; e.g. one ego, as the paper's heterogeneous table), and are also
    given per agent (``per_agent``); selection rates count every agent.
    ``on_step(env, frames)`` is called after every step (e.g. to render a frame)."""
    if receivers is not None and not set(receivers) <= set(env.possible_agents):
        unknown = sorted(set(receivers) - set(env.possible_agents))
        raise ValueError(f"evaluate receivers: {unknown} are not agents of {env.possible_agents}")
    from .progress import progress_bar

    eps = list(range(episodes)) if isinstance(episodes, int) else list(episodes)
    n_types = env.n_types
    metric = env.config.metric
    acc = APAccumulator(thresholds_of(metric), metric)
    n_bytes, rewards, owner, episode_of = [], [], [], []  # per pooled receiver-frame
    weathers = []  # per episode: its stratum for the bootstrap
    air = []  # per frame: the bytes all senders put on the air (shared channel)
    picked = np.zeros(n_types)
    slots = 0
    context: list = []
    frames = 0
    bar = progress_bar(
        total=len(eps) * env.config.episode.max_cycles,
        desc=desc or getattr(policy, "name", "policy"),
        progress=progress,
        leave=False,
    )
    for k, ep in enumerate(eps):
        policy.reset(seed=k)
        obs, _ = env.reset(seed=k, options={"episode": ep})
        weathers.append(episode_weather(env.unwrapped.config.scene, env.unwrapped.frame_state.frame.episode_seed))
        while env.agents:
            acted, acting, state = obs, list(env.agents), env.unwrapped.frame_state
            # a malformed action is the env's ActionError, before anything is booked
            obs, rew, _, _, info = env.step(policy.act(obs))
            for a, req in zip(acting, env.unwrapped.last_request):  # the requests as the env checked them
                live = peer_mask(acted[a])
                picked += req[live].sum(axis=0)
                slots += int(live.sum())
                context += decision_context(env, state, env.possible_agents.index(a), req, live)
            if info and "air_bytes" in next(iter(info.values())):
                air.append(sum(i["air_bytes"] for i in info.values()))
            for a in info if receivers is None else [a for a in info if a in receivers]:
                acc.add(env.last_detections[a], env.last_gt[a])
                owner.append(a)
                episode_of.append(k)
                n_bytes.append(info[a]["bytes"])
                rewards.append(rew[a])
            frames += 1
            bar.update()
            if on_step is not None:
                on_step(env, frames)
    bar.close()
    mean_bytes = float(np.mean(n_bytes)) if n_bytes else 0.0
    per_agent = {}
    for a in dict.fromkeys(owner):
        mine = [k for k, o in enumerate(owner) if o == a]
        per_agent[a] = {"ap": acc.select(mine).ap(), "bytes_per_frame": float(np.mean([n_bytes[k] for k in mine]))}
    return EvalResult(
        ap=acc.ap(),
        bytes_per_frame=mean_bytes,
        comm_log2=comm_log2(mean_bytes),
        selection={t: float(picked[i] / max(slots, 1)) for i, t in enumerate(env.config.feature_types)},
        frames=frames,
        agent_frames=acc.n_frames,
        reward=float(np.mean(rewards)) if rewards else 0.0,
        metric=metric,
        per_agent=per_agent,
        air_bytes_per_frame=float(np.mean(air)) if air else None,
        episode_frames=episode_frames(acc, episode_of, n_bytes, weathers, metric),
        decisions=dict(
            zip(("weather", "receiver_kind", "peer_kind", "distance_band", "option"), map(list, zip(*context)))
        )
        if context
        else {},
    )
