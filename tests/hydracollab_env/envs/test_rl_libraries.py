"""The RL libraries researchers use, unmodified, on the envs: SuperSuit's wrappers on the flat PettingZoo env,
Stable-Baselines3's checker and PPO on the compact action (SB3 refused the Dict action)."""

import gymnasium
import numpy as np
import pytest
from conftest import SMALL

import hydracollab_env as hc

ss = pytest.importorskip("supersuit")
sb3 = pytest.importorskip("stable_baselines3")

TINY = {**SMALL, "episode": {"max_cycles": 3}}


@pytest.mark.parametrize("actions", ["cells", "options"])
def test_supersuits_obs_wrappers_and_concat_vec_envs_take_the_flat_env(actions):
    env = hc.parallel_env("v2xr", flat=True, actions=actions, **TINY)
    env = ss.normalize_obs_v0(ss.dtype_v0(ss.flatten_v0(env), np.float32), env_min=0.0, env_max=1.0)
    obs, _ = env.reset(seed=0)
    assert all(o.shape == (61460,) and o.dtype == np.float32 for o in obs.values())
    vec = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), 2, num_cpus=0, base_class="stable_baselines3")
    assert vec.num_envs == 2 * len(env.possible_agents)
    first = vec.reset()
    assert first.shape == (vec.num_envs, 61460)
    for _ in range(4):  # past an episode's end (3 frames): the vector env resets it
        obs, rewards, dones, _ = vec.step(np.stack([vec.action_space.sample() for _ in range(vec.num_envs)]))
        assert obs.shape == first.shape and np.all((rewards >= -1e3) & (rewards <= 1.0))
    vec.close()


def test_sb3_accepts_the_options_action_and_its_checker_passes():
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_checker import check_env

    env = gymnasium.make("hydracollab/V2XR-v1", actions="options", **TINY)
    check_env(env.unwrapped, warn=False)
    model = PPO("MultiInputPolicy", env, n_steps=8, batch_size=8, n_epochs=1, seed=0)
    model.learn(8)
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(action)
    with pytest.raises(AssertionError, match="action space"):
        PPO("MultiInputPolicy", gymnasium.make("hydracollab/V2XR-v1", **TINY))  # the Dict action: SB3 refuses it
