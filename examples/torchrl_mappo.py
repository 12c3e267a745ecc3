"""torchrl's multi-agent PPO recipe (MAPPO: a shared-parameter policy, a centralised critic) on the
native torchrl env with the compact action.

    python examples/torchrl_mappo.py                    # 10 iterations of 400 frames
    python examples/torchrl_mappo.py --quick            # a smoke run: 1 iteration of 20 frames, 2 scenes

The recipe is torchrl's multi-agent PPO tutorial's: ``MultiAgentMLP`` policy and critic,
``ProbabilisticActor``, ``ClipPPOLoss``, ``GAE`` and ``Collector``, on
``hydracollab_env.torchrl_env(actions="options")``, whose action is one tensor
``("agents", "action")`` (B, A, P) of options (one per peer slot), so the tutorial's keys work as
they are. Two things are this env's own: ``MapFeatures`` average-pools the confidence maps
(61,440 cells per agent) before the MLPs, and the policy's distribution is one categorical per
peer slot, their log-probabilities summed per agent (``SlotCategorical``), so each agent has one
log-prob ratio against its advantage. Frames are independent decisions (communication never
changes traffic), so the discount is 0 by default.
"""

from __future__ import annotations

import argparse
import inspect

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torch.distributions import Categorical, Independent
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
from torchrl.modules import MultiAgentMLP, ProbabilisticActor
from torchrl.objectives import ClipPPOLoss, ValueEstimators

import hydracollab_env as hc
from hydracollab_env.evaluation import replay_overrides

# torchrl >= 0.12 would register the policy's transforms; this policy keeps no state between frames
# (0.11, the lowest torchrl the package is tested on, beside BenchMARL, has no such argument)
COLLECTOR_KWARGS = (
    {"auto_register_policy_transforms": False}
    if "auto_register_policy_transforms" in inspect.signature(Collector.__init__).parameters
    else {}
)
MAPS = ("own", "peers")
SMALL_KEYS = ("peer_mask", "available", "budget")
TINY = (6, 2)  # --quick: episodes of 6 frames, banks of 2 episodes (replay_overrides)


class MapFeatures(nn.Module):
    """One agent's observation keys -> (..., A, D) features: the maps average-pooled `pool` x `pool`."""

    def __init__(self, pool: int = 4):
        super().__init__()
        self.pool = pool

    def forward(self, own, peers, peer_mask, available, budget):
        lead = own.shape[:-3]
        parts = []
        for x in (own, peers):
            h, w = x.shape[-2:]
            pooled = nn.functional.avg_pool2d(x.reshape(-1, 1, h, w), self.pool)
            parts.append(pooled.reshape(*lead, -1))
        parts += [x.reshape(*lead, -1).float() for x in (peer_mask, available, budget)]
        return torch.cat(parts, dim=-1)


def SlotCategorical(logits: torch.Tensor) -> Independent:
    """One categorical per peer slot (logits (..., P, O)), the slots' log-probs summed."""
    return Independent(Categorical(logits=logits), 1)


def build(env, hidden: int = 64):
    """(policy, critic) of the recipe for `env`'s shapes."""
    core = env.core
    n_a, n_p, n_o = core.n_agents, core.n_peers, core.n_options
    keys = [("agents", "observation", k) for k in MAPS + SMALL_KEYS]
    features = TensorDictModule(MapFeatures(), in_keys=keys, out_keys=[("agents", "features")])
    n_in = features(env.reset())["agents", "features"].shape[-1]
    mlp = MultiAgentMLP(n_in, n_p * n_o, n_a, centralized=False, share_params=True, depth=2, num_cells=hidden)
    logits = nn.Sequential(mlp, nn.Unflatten(-1, (n_p, n_o)))
    policy = ProbabilisticActor(
        TensorDictSequential(
            features, TensorDictModule(logits, in_keys=[("agents", "features")], out_keys=[("agents", "logits")])
        ),
        in_keys={"logits": ("agents", "logits")},
        out_keys=[("agents", "action")],
        distribution_class=SlotCategorical,
        return_log_prob=True,
        log_prob_key=("agents", "action_log_prob"),
    )
    critic_mlp = MultiAgentMLP(n_in, 1, n_a, centralized=True, share_params=True, depth=2, num_cells=hidden)
    critic = TensorDictSequential(
        features,
        TensorDictModule(critic_mlp, in_keys=[("agents", "features")], out_keys=[("agents", "state_value")]),
    )
    return policy, critic


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--iterations", type=int, default=None, help="collect + update iterations (default 10; --quick 1)")
    ap.add_argument(
        "--frames-per-batch",
        type=int,
        default=None,
        help=("env frames (all scenes) per iteration (default 400; --quick 20)"),
    )
    ap.add_argument("--num-envs", type=int, default=None, help="scenes stepped together (default 4; --quick 2)")
    ap.add_argument("--gamma", type=float, default=0.0, help="discount (frames are independent: 0)")
    ap.add_argument("--seed", type=int, default=0, help="torch's and the env's seed")
    ap.add_argument(
        "--quick",
        action="store_true",
        help=(
            "a smoke run (under a minute): tiny scene banks (2 episodes of "
            "6 frames), 1 iteration of 20 frames, 2 scenes"
        ),
    )
    args = ap.parse_args()
    for name, full, quick in (("iterations", 10, 1), ("frames_per_batch", 400, 20), ("num_envs", 4, 2)):
        if getattr(args, name) is None:
            setattr(args, name, quick if args.quick else full)
    torch.manual_seed(args.seed)
    over = replay_overrides("train", *(TINY if args.quick else ()))
    env = hc.torchrl_env("v2xr", num_envs=args.num_envs, seed=args.seed, actions="options", **over)
    policy, critic = build(env)
    collector = Collector(
        env,
        policy,
        frames_per_batch=args.frames_per_batch,
        total_frames=args.frames_per_batch * args.iterations,
        **COLLECTOR_KWARGS,
    )
    loss = ClipPPOLoss(policy, critic, clip_epsilon=0.2, entropy_coeff=0.01, normalize_advantage=False)
    loss.set_keys(
        reward=("agents", "reward"),
        action=("agents", "action"),
        sample_log_prob=("agents", "action_log_prob"),
        value=("agents", "state_value"),
        done=("agents", "done"),
        terminated=("agents", "terminated"),
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=args.gamma, lmbda=0.9)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-4)
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(args.frames_per_batch // args.num_envs * args.num_envs),
        sampler=SamplerWithoutReplacement(),
        batch_size=100,
    )
    for it, batch in enumerate(collector):
        with torch.no_grad():
            loss.value_estimator(
                batch, params=loss.critic_network_params, target_params=loss.target_critic_network_params
            )
        buffer.extend(batch.reshape(-1))
        for _ in range(len(buffer) // 100):
            parts = loss(buffer.sample())
            total = parts["loss_objective"] + parts["loss_critic"] + parts["loss_entropy"]
            optim.zero_grad()
            total.backward()
            optim.step()
        buffer.empty()
        reward = batch["next", "agents", "reward"].mean().item()
        print(f"iteration {it}: mean reward {reward:.4f}, {batch.numel()} frames")
    collector.shutdown()


if __name__ == "__main__":
    main()
