"""``csa_gate``: the learned CSA gate as a Policy.

The gate picks, per live peer, ``top_k`` of {feature types, "nothing"}
(deterministic top-k; ``stochastic=True`` samples from its softmax, the soft gate
of training); the cells come from the adaptive-collaboration masks
(``hydracollab_env.decision.masks.adaptive_regions``, the same code as
``hydracollab_rule``) at lambda = ``threshold``, by default the lambda the gate was
trained with (its checkpoint's ``threshold``).

``checkpoint`` is a file or a shipped gate's name (``checkpoints/<preset>/<name>.pt``,
see :mod:`agents.checkpoint`); without one (and without ``model``) the policy loads
``scenario``'s default shipped gate, as ``baselines.make_for(env, "csa_gate")`` does.
``cells="where2comm"`` takes Where2comm's cells instead (the ablation's "no adaptive
collaboration" row with the learned gate).

A checkpoint must be made for the env it acts in: its scenario (the ``scenario`` given)
and, through ``make_for`` (``env_spec``), its feature types, peer slots, grid and top-k;
a mismatch is a ``CheckpointError`` naming the field, at construction.
"""

from __future__ import annotations

import warnings

import numpy as np
import torch

from agents.checkpoint import CheckpointError, default_gate, is_lambda, load, shipped_gates
from agents.csa_gate import LINK_KEYS, CSAGate, link_features, top_k_choice
from baselines.fixed_gate import check_cells, gate_regions
from baselines.protocol import action, available_types, own_maps, peer_maps, peer_mask, shape_of
from hydracollab_env.decision.layout import sensor_info as layout_sensor_info
from hydracollab_env.decision.options import option_map, slot_actions

GATE_SHAPE = ("n_types", "n_peers", "height", "width", "top_k")  # what a checkpoint must share with its env


def misfit(checkpoint: str, env_spec: dict | None) -> str | None:
    """Why `checkpoint` cannot act in an env of `env_spec` (its shapes, :data:`GATE_SHAPE`), or None."""
    expect = {k: v for k, v in (env_spec or {}).items() if k in GATE_SHAPE}
    try:
        load(checkpoint, expect or None)
    except CheckpointError as exc:
        return str(exc)
    return None


def batch_observations(observations: dict, agents: list, link: bool = False, sensor_info: bool = False) -> tuple:
    """Env observation dicts of `agents` -> the gate's tensors (own, peers, peer_mask, available[, link
    features][, sensor reports]: :func:`agents.csa_gate.link_features` for a gate with ``link``, the
    ``sensor_info`` observation (N, P, S, F) for a gate with ``sensor_info``)."""
    own = torch.from_numpy(np.stack([own_maps(observations[a]) for a in agents]))
    peers = torch.from_numpy(np.stack([peer_maps(observations[a]) for a in agents]))
    mask = torch.from_numpy(np.stack([peer_mask(observations[a]) for a in agents]).astype(np.float32))
    avail = torch.from_numpy(np.stack([observations[a]["available"] for a in agents]).astype(np.float32))
    out = (own, peers, mask, avail)
    if link:
        stacked = {k: torch.from_numpy(np.stack([observations[a][k] for a in agents])) for k in LINK_KEYS
                   if k in observations[agents[0]]}  # fmt: skip
        out += (link_features(mask, **stacked),)
    if sensor_info:
        reports = [layout_sensor_info(observations[a]) for a in agents]
        if any(r is None for r in reports):
            raise ValueError("this gate reads its peers' sensor reports: the env needs comm.sensor_info = true")
        out += (torch.from_numpy(np.stack(reports)),)
    return out


def env_action(
    obs: dict, choice: np.ndarray, threshold: float, cells: str = "adaptive", options: str = "types"
) -> dict:
    """Env actions from gate choices (..., P, O) bool ("nothing" last) for one agent's observation or
    a batch of them (leading dims ``...``, no loop over samples). A "types" gate's chosen types get
    the cells of the adaptive masks (the method's) or, for the ablation, of Where2comm's rule; a
    "modes" or "span" gate's one option per peer is its own request and cells
    (:func:`decision.options.slot_actions`)."""
    n_t = shape_of(obs)[1]
    live = peer_mask(obs)
    if options != "types":
        req, regions = slot_actions(obs, np.asarray(choice, dtype=bool).argmax(axis=-1), options, threshold)
        return action(req, regions, live)
    req = np.asarray(choice, dtype=bool)[..., :n_t] & available_types(obs)[1] & live[..., None]
    return action(req, gate_regions(obs, req, threshold, cells), live)


class CSAGatePolicy:
    name = "csa_gate"

    def __init__(
        self,
        checkpoint: str | None = None,
        threshold: float | None = None,
        stochastic: bool = False,
        model: CSAGate | None = None,
        feature_types: tuple | None = None,
        scenario: str = "v2xr",
        cells: str = "adaptive",
        env_spec: dict | None = None,
        seed: int | None = None,
    ):
        self.cells = check_cells("csa_gate", cells)
        if model is None:
            checkpoint = default_gate(scenario) if checkpoint is None else str(checkpoint)
            expect = {"n_types": len(feature_types)} if feature_types else {}
            expect.update({k: v for k, v in (env_spec or {}).items() if k in GATE_SHAPE})
            model, self.meta = load(checkpoint, expect or None)
            made_for = self.meta.get("scenario")
            if made_for != scenario:
                raise CheckpointError(
                    f"checkpoint {checkpoint}: made for scenario {made_for!r}, this env is {scenario!r} "
                    "(make_for(env, 'csa_gate') passes the env's scenario)"
                )
            reads, given = model.cfg.sensor_info, (env_spec or {}).get("sensor_info")
            if reads and given is not None and reads != given:
                raise CheckpointError(
                    f"checkpoint {checkpoint}: reads {reads} sensor-report features a peer, this env's observation "
                    f"gives {given} (comm.sensor_info, comm.sensor_sectors); it was trained in world version "
                    f"{self.meta.get('version', 1)}: build the env with version={self.meta.get('version', 1)}"
                )
        else:
            self.meta = {}
        self.model = model.eval()
        if threshold is None:
            threshold = self.meta.get("threshold", 0.3)
        try:
            self.threshold = float(threshold)
        except (TypeError, ValueError):
            self.threshold = float("nan")
        if not is_lambda(self.threshold):
            raise ValueError(f"csa_gate threshold: expected the masks' lambda in [0, 1], got {threshold!r}")
        self.stochastic = bool(stochastic)
        self.checkpoint = checkpoint
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        self.gen = torch.Generator().manual_seed(0 if seed is None else int(seed))

    @classmethod
    def pareto_points(
        cls,
        feature_types: tuple,
        quick: bool,
        scenario: str = "v2xr",
        shared: bool = False,
        version: int = 1,
        env_spec: dict | None = None,
    ) -> list:
        """One point per gate shipped for the scenario (``checkpoints/<scenario>/*.pt``) and trained in world
        `version` (its metadata's ``version``, 1 when absent); a gate trained on a shared channel (its
        metadata's ``channel``) only in a `shared` sweep; a gate whose shapes do not fit `env_spec`
        (``baselines.env_spec``: e.g. another ``comm.max_peers``) is left out with a warning."""
        metas = {n: load(n)[1] for n in shipped_gates(scenario)}
        points = []
        for n, m in metas.items():
            if m.get("version", 1) != version or (not shared and m.get("channel", "independent") == "shared"):
                continue
            why = misfit(n, env_spec)
            if why:
                warnings.warn(f"csa_gate {n} left out of the sweep: {why}", stacklevel=2)
                continue
            points.append({"checkpoint": n})
        return points

    def choices(self, observations: dict) -> dict:
        agents = list(observations)
        with torch.no_grad():
            cfg = self.model.cfg
            logits = self.model(*batch_observations(observations, agents, cfg.link, bool(cfg.sensor_info)))
            if self.stochastic:
                probs = torch.softmax(logits, dim=-1)
                idx = torch.multinomial(probs.reshape(-1, probs.shape[-1]), 1, generator=self.gen).reshape(
                    probs.shape[:-1]
                )
                pick = torch.zeros_like(logits, dtype=torch.bool).scatter(-1, idx.unsqueeze(-1), True)
            else:
                pick = top_k_choice(logits, self.model.cfg.top_k)
        return {a: pick[k].numpy() for k, a in enumerate(agents)}

    def act_options(self, observations: dict, option_set: str = "types") -> dict:
        """agent -> (P,) int64: the gate's choice per peer slot as an option of `option_set` (an env's
        ``actions="options"`` with that ``reward.option_set``); a top-k > 1 gate picks several types
        per slot, which no single option is (ValueError). Its cells are then the env's (the adaptive
        masks at ``reward.option_threshold``), not the policy's ``threshold`` / ``cells``; into the
        ``"span"`` set, the span option of its type at the policy's ``threshold``."""
        cfg = self.model.cfg
        if cfg.top_k != 1:
            raise ValueError(
                f"csa_gate act_options: a top-{cfg.top_k} gate picks several types per slot; needs top_k 1"
            )
        to = option_map(cfg.options, option_set, cfg.n_types, self.threshold)
        return {a: to[c.argmax(axis=-1)] for a, c in self.choices(observations).items()}

    def act(self, observations: dict) -> dict:
        choices = self.choices(observations)
        opts = self.model.cfg.options
        return {a: env_action(observations[a], c, self.threshold, self.cells, opts) for a, c in choices.items()}
