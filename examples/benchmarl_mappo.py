"""BenchMARL's MAPPO on hydracollab: a BenchMARL task over the native torchrl env, run unmodified.

    python examples/benchmarl_mappo.py --quick      # 2 iterations on a tiny bank (a test runs this)
    python examples/benchmarl_mappo.py              # 20,000 frames on the v2xr train split

BenchMARL 1.5.2 needs ``torchrl<0.12``, inside this package's range, so it installs beside it (``.ci/run``
does the same, and runs this example there):

    pip install torch==2.13.0 && pip install -e ".[rl]" benchmarl==1.5.2   # pip picks torchrl 0.11.1

BenchMARL's discrete algorithms take one categorical action per agent; the env's compact action is
one option per peer slot (``actions="options"``, ``MultiDiscrete([O] * P)``). :class:`JointOptions`
is the torchrl transform between them: the joint choice k of an agent is its slot options in base O
(option of slot p = ``k // O**p % O``; O**P = 256 on v2xr). :class:`PooledMaps` gives BenchMARL's MLP
one flat feature vector per agent (the maps average-pooled, with the peer mask, types and budget).
"""

from __future__ import annotations

import argparse
import tempfile

import torch
from benchmarl.algorithms import MappoConfig
from benchmarl.environments.common import TaskClass
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models.mlp import MlpConfig
from tensordict import TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import Compose, EnvBase, Transform, TransformedEnv

import hydracollab_env as hc
from hydracollab_env.decision.options import n_options

GROUP = "agents"
POOL = 8  # the maps average-pooled 8 x 8: v2xr's 32 x 128 grid -> 4 x 16


class JointOptions(Transform):
    """One categorical per agent, k in [0, O**P), for the env's (P,) options: slot p's option is
    ``k // O**p % O``. Inverse only: the policy writes k, the env gets the options."""

    def __init__(self, n_options: int, n_slots: int):
        super().__init__(in_keys_inv=[(GROUP, "action")], out_keys_inv=[(GROUP, "action")])
        self.n_options, self.n_slots = n_options, n_slots
        self.register_buffer("radix", torch.tensor([n_options**p for p in range(n_slots)], dtype=torch.int64))

    def _inv_apply_transform(self, joint: torch.Tensor) -> torch.Tensor:
        return (joint.long().unsqueeze(-1) // self.radix) % self.n_options

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        spec = input_spec["full_action_spec"][GROUP, "action"]
        joint = Categorical(self.n_options**self.n_slots, shape=spec.shape[:-1], dtype=torch.int64)
        input_spec["full_action_spec"][GROUP, "action"] = joint
        return input_spec


class PooledMaps(Transform):
    """(GROUP, "features"): per agent its own and its peers' maps average-pooled POOL x POOL and
    flattened, then the peer mask, the types each agent has and the budget."""

    KEYS = ("own", "peers", "peer_mask", "available", "budget")

    def __init__(self):
        super().__init__(in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "features")])

    def features(self, obs: TensorDictBase) -> torch.Tensor:
        lead = obs["own"].shape[:-3]
        own = torch.nn.functional.avg_pool2d(obs["own"].flatten(0, -4), POOL).reshape(*lead, -1)
        peers = obs["peers"]
        pooled = torch.nn.functional.avg_pool2d(peers.flatten(0, -4), POOL).reshape(*lead, -1)
        flags = [obs[k].to(torch.float32).reshape(*lead, -1) for k in ("peer_mask", "available", "budget")]
        return torch.cat([own, pooled, *flags], dim=-1)

    def _call(self, td: TensorDictBase) -> TensorDictBase:
        td.set((GROUP, "features"), self.features(td.get((GROUP, "observation"))))
        return td

    def _reset(self, td: TensorDictBase, td_reset: TensorDictBase) -> TensorDictBase:
        return self._call(td_reset)

    def transform_observation_spec(self, spec: Composite) -> Composite:
        zeros = spec[GROUP, "observation"].zero()
        n = self.features(zeros).shape[-1]
        spec[GROUP, "features"] = Unbounded(shape=(*zeros.batch_size, n), dtype=torch.float32)
        return spec


class HydraCollabTask(TaskClass):
    """A BenchMARL task: `name` is the preset, `config` the env's overrides (``parallel_env``'s)."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed, device):
        def make() -> EnvBase:
            env = hc.torchrl_env(self.name, num_envs=num_envs, seed=seed, actions="options", **self.config)
            cfg = env.core.config
            n_opt = n_options(cfg.reward.option_set, len(cfg.feature_types))
            return TransformedEnv(env, Compose(JointOptions(n_opt, env.core.n_peers), PooledMaps()))

        return make

    def supports_continuous_actions(self) -> bool:
        return False

    def supports_discrete_actions(self) -> bool:
        return True

    def max_steps(self, env: EnvBase) -> int:
        return env.base_env.core.config.episode.max_cycles

    def has_render(self, env: EnvBase) -> bool:
        return False

    def group_map(self, env: EnvBase) -> dict:
        return {GROUP: list(env.base_env.possible_agents)}

    def observation_spec(self, env: EnvBase) -> Composite:
        spec = env.full_observation_spec_unbatched[GROUP].clone()  # BenchMARL's specs are per scene
        return Composite({GROUP: Composite({"features": spec["features"]}, shape=spec.shape)})

    def info_spec(self, env: EnvBase):
        return None

    def state_spec(self, env: EnvBase):
        return None

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase):
        return None

    @staticmethod
    def env_name() -> str:
        return "hydracollab"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="2 iterations on a tiny bank (tests)")
    ap.add_argument("--frames", type=int, default=20_000, help="frames to train")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    scene = {"split": "train"}
    if args.quick:
        scene["bank_episodes"] = {"train": 2, "test": 2}
    task = HydraCollabTask("v2xr", {"scene": scene, "episode": {"max_cycles": 4 if args.quick else 50}})
    cfg = ExperimentConfig.get_from_yaml()
    batch = 40 if args.quick else 1000  # frames of all envs per iteration
    cfg.max_n_frames = 2 * batch if args.quick else args.frames
    cfg.on_policy_collected_frames_per_batch = batch
    cfg.on_policy_n_envs_per_worker = 2 if args.quick else 4
    cfg.on_policy_minibatch_size = 20 if args.quick else 200
    cfg.on_policy_n_minibatch_iters = 2 if args.quick else 10
    cfg.gamma = 0.0  # every frame is an independent decision: communication never changes traffic
    cfg.lr = 3e-4
    cfg.evaluation = False
    cfg.loggers = ["csv"]
    cfg.create_json = False
    cfg.checkpoint_at_end = False
    cfg.save_folder = tempfile.mkdtemp(prefix="benchmarl-")
    cfg.render = False
    experiment = Experiment(
        task=task,
        algorithm_config=MappoConfig.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=args.seed,
        config=cfg,
    )
    experiment.run()
    print(
        f"BenchMARL MAPPO on hydracollab v2xr: {experiment.total_frames} frames in "
        f"{experiment.n_iters_performed} iterations, last mean return {float(experiment.mean_return):.3f}"
    )


if __name__ == "__main__":
    main()
