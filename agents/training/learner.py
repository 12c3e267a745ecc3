"""The learner: the gate, its critic, the collection policy and one algorithm's loss over a torchrl env.

``build_learner(env, args)`` picks the algorithm by ``args.credit`` (:data:`ALGORITHMS`: one
module each, a loss and an update); ``Learner.update`` runs that module's update.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import Collector
from torchrl.modules import ProbabilisticActor

from agents.csa_gate import CSAGate, GateConfig
from agents.training import agent_ppo, options, peer_ppo
from agents.training.modules import ChoiceToEnvAction, Critic, GateLogits, PeerChoices, link_keys, obs_keys
from hydracollab_env.envs.torchrl_env import GROUP as G

ALGORITHMS = {"options": options, "peer": peer_ppo, "agent": agent_ppo}  # --credit -> its module
DEFAULT_LR = {"options": 3e-3, "peer": 1e-3, "agent": 1e-3}


@dataclass
class Learner:
    """The gate, its critic and one algorithm's pieces over one batched env (what an iteration needs)."""

    env: object  # hydracollab_env.torchrl_env
    gate: CSAGate
    critic_net: Critic
    policy: TensorDictSequential  # actor (soft gate) then the env action
    gae: object | None  # agent credit's GAE
    loss: torch.nn.Module
    optim: torch.optim.Optimizer
    algorithm: ModuleType  # one of ALGORITHMS
    link: tuple = ()  # the link observation keys the gate reads (modules.link_keys)

    def collector(self, args, total_frames: int) -> Collector:
        # return_same_td: each batch is used up (GAE, PPO epochs) before the next is collected, so the
        # collector may refill one buffer instead of cloning ~1 MB of maps per frame
        return Collector(
            self.env,
            self.policy,
            frames_per_batch=args.frames_per_batch,
            total_frames=total_frames,
            return_same_td=True,
        )

    def update(self, batch, args) -> tuple:
        """The algorithm's update of one collected batch -> (flat batch, per-minibatch loss stats)."""
        return self.algorithm.update(self, batch, args)

    def epochs(self, args, n: int, loss_of) -> list:
        """`args.epochs` passes of shuffled minibatches, one Adam step each -> per-minibatch loss stats."""
        stats = []
        for _ in range(args.epochs):
            perm = torch.randperm(n)
            for start in range(0, n, args.minibatch):
                out = loss_of(perm[start : start + args.minibatch])
                total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
                self.optim.zero_grad()
                total.backward()
                torch.nn.utils.clip_grad_norm_(self.loss.parameters(), 1.0)
                self.optim.step()
                stats.append({k: v.item() for k, v in out.items() if v.numel() == 1})
        return stats


def build_learner(env, args) -> Learner:
    """A fresh gate and critic with `args.credit`'s algorithm over the torchrl `env` (``args``: the
    fields of ``scripts/train.py``'s Args: credit, critic, threshold, options, link, lr, clip, entropy,
    discount, lmbda)."""
    if args.credit not in ALGORITHMS:
        raise SystemExit(f"--credit {args.credit!r}: expected one of {sorted(ALGORITHMS)}")
    algorithm = ALGORITHMS[args.credit]
    algorithm.check(args)
    gate_cfg = GateConfig.for_env(env.core, options=args.options, link=args.link)
    gate = CSAGate(gate_cfg)
    link = link_keys(gate, env.core.single_observation_space.spaces)
    critic_net = Critic(
        gate_cfg.n_types,
        gate_cfg.n_peers,
        centralised=args.critic == "mappo",
        outputs=algorithm.critic_outputs(gate_cfg.n_peers),
    )
    gate_logits = GateLogits(gate, link)
    logits = TensorDictModule(gate_logits, in_keys=obs_keys(G, link), out_keys=[(G, "logits")])
    actor = ProbabilisticActor(
        logits,
        in_keys={"logits": (G, "logits")},
        out_keys=[(G, "choice")],
        distribution_class=PeerChoices,
        return_log_prob=True,
        log_prob_key=(G, "choice_log_prob"),
    )
    to_env = TensorDictModule(
        ChoiceToEnvAction(args.threshold, gate_cfg.options),
        in_keys=obs_keys(G) + [(G, "choice")],
        out_keys=[(G, "action", "request"), (G, "action", "regions")],
    )
    policy = TensorDictSequential(actor, to_env)
    loss, gae = algorithm.build(gate_logits, critic_net, actor, args)
    optim = torch.optim.Adam(loss.parameters(), lr=args.lr or DEFAULT_LR[args.credit])
    return Learner(env, gate, critic_net, policy, gae, loss, optim, algorithm, link)
