"""The native torchrl env: torchrl's spec check, and the vector env's numbers under the same actions."""

import pytest
import torch

import hydracollab_env as hc


@pytest.mark.parametrize("scenario", ["v2xr", "v2xr_dense"])  # the crowded preset: K slots, peer_identity
def test_torchrl_env_passes_check_env_specs_and_its_rollout_is_the_vector_envs(scenario, small_overrides):
    from torchrl.envs.utils import check_env_specs

    over = {**small_overrides, "episode": {"max_cycles": 4}}
    env = hc.torchrl_env(scenario, num_envs=2, seed=3, **over)
    check_env_specs(env)
    env.set_seed(3)
    td = env.rollout(9, break_when_any_done=False)  # two partial resets per sub-env on the way
    assert td.batch_size == (2, 9)
    done = td["next", "done"].squeeze(-1)
    assert done[:, 3].all() and done[:, 7].all() and done.sum() == 4
    venv = hc.vector_env(scenario, num_envs=2, **over)
    obs, _ = venv.reset(seed=3)
    for t in range(9):
        for key, value in obs.items():  # every observation key, peer_identity included on the crowded preset
            got = td["agents", "observation", key][:, t]
            assert torch.equal(got, torch.from_numpy(value).to(got.dtype)), key
        actions = {k: td["agents", "action", k][:, t].numpy() for k in ("request", "regions")}
        obs, rew, _, trunc, info = venv.step(actions)
        assert torch.allclose(td["next", "agents", "reward"][:, t, :, 0], torch.from_numpy(rew).float())
        assert torch.equal(td["next", "agents", "info", "bytes"][:, t], torch.from_numpy(info["bytes"]).float())
        assert torch.equal(td["next", "agents", "truncated"][:, t, :, 0], torch.from_numpy(trunc))


def test_an_action_tensor_that_requires_grad_is_an_action_error_and_changes_nothing(small_overrides):
    """Hardening IV, 12: it was a raw RuntimeError (``Tensor.numpy()`` on a tensor that requires grad)."""
    env = hc.torchrl_env("v2xr", num_envs=2, seed=3, actions="options", **small_overrides)
    ref = hc.torchrl_env("v2xr", num_envs=2, seed=3, actions="options", **small_overrides)
    td, want = env.reset(), ref.reset()
    zero = env.full_action_spec[("agents", "action")].zero()
    td[("agents", "action")] = zero.float().requires_grad_(True)
    with pytest.raises(hc.ActionError, match="requires grad"):
        env.step(td)
    td[("agents", "action")] = zero
    want[("agents", "action")] = zero.clone()
    got, ref_out = env.step(td)["next"], ref.step(want)["next"]
    assert torch.equal(got["agents", "reward"], ref_out["agents", "reward"])
    assert torch.equal(got["agents", "observation", "peers"], ref_out["agents", "observation", "peers"])
