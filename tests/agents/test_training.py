"""The torchrl pieces of training: the batched choice -> action equals the per-sample Policy code."""

import numpy as np
import torch

import hydracollab_env as hc
from agents.policy import env_action
from agents.training import ChoiceToEnvAction


def test_choice_to_env_action_equals_env_action_sample_by_sample(small_overrides):
    venv = hc.vector_env("v2xr", num_envs=3, **small_overrides)
    obs, _ = venv.reset(seed=0)
    n_b, n_a, p, t = 3, venv.n_agents, venv.n_peers, venv.n_types
    choice = torch.from_numpy(np.random.default_rng(0).integers(0, t + 1, (n_b, n_a, p)))
    module = ChoiceToEnvAction(0.3)
    module.chunk = 4  # several chunks, one of them partial
    tensors = [torch.from_numpy(obs[k]) for k in ("own", "peers", "peer_mask", "available")]
    req, reg = module(*tensors, choice)
    assert req.shape == (n_b, n_a, p * t) and reg.shape == (n_b, n_a, p) + venv.grid_shape
    for b in range(n_b):
        for a in range(n_a):
            one = {k: v[b, a] for k, v in obs.items()}
            onehot = np.eye(t + 1, dtype=bool)[choice[b, a].numpy()]
            want = env_action(one, onehot, 0.3)
            assert np.array_equal(req[b, a].numpy(), want["request"])
            assert np.array_equal(reg[b, a].numpy(), want["regions"])


class FreeLogits(torch.nn.Module):
    """A stand-in for GateLogits: free logits (N, A, P, T + 1), masked like the gate's."""

    def __init__(self, n, a, p, t):
        super().__init__()
        from types import SimpleNamespace

        self.param = torch.nn.Parameter(torch.zeros(n, a, p, t + 1))
        self.gate = SimpleNamespace(cfg=SimpleNamespace(n_types=t))

    def forward(self, own, peers, peer_mask, available):
        from agents.csa_gate import mask_logits

        n, a, p, t1 = self.param.shape
        flat = mask_logits(
            self.param.reshape(n * a, p, t1), peer_mask.reshape(n * a, p), available.reshape(n * a, -1), t1 - 1
        )
        return flat.reshape(n, a, p, t1)


def _toy_obs(n=6, a=2, p=3, t=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    mask = (torch.rand(n, a, p, generator=g) > 0.2).to(torch.int8)
    avail = (torch.rand(n, a, (p + 1) * t, generator=g) > 0.3).to(torch.int8)
    own = torch.zeros(n, a, t, 4, 4)
    return [own, torch.zeros(n, a, p, t, 4, 4), mask, avail]


def test_option_value_loss_fits_each_allowed_options_value_and_its_top_1_is_the_best_option():
    from agents.training import OptionValueLoss, choosable

    n, a, p, t = 6, 2, 3, 3
    obs = _toy_obs(n, a, p, t)
    logits = FreeLogits(n, a, p, t)
    loss = OptionValueLoss(logits, q_scale=0.05)
    values = torch.zeros(n, a, p, t + 1)
    values[..., 0], values[..., 1], values[..., 2] = -0.02, 0.05, -0.01  # type 1 is worth 0.05 AP over nothing
    opt = torch.optim.Adam(logits.parameters(), lr=0.05)
    for _ in range(300):
        out = loss(obs, values)
        opt.zero_grad()
        out["loss_objective"].backward()
        opt.step()
    has = choosable(obs[2], obs[3], t)
    allowed = torch.cat([obs[3].reshape(n, a, p + 1, t)[..., 1:, :].bool() & obs[2].bool()[..., None],
                         torch.ones(n, a, p, 1, dtype=torch.bool)], -1)  # fmt: skip
    fitted = logits(*obs).detach() * 0.05
    assert torch.allclose(fitted[has[..., None] & allowed], values[has[..., None] & allowed], atol=1e-3)
    best = torch.where(allowed[..., 1], 1, torch.full_like(has, t, dtype=torch.long))  # type 1, else nothing
    assert torch.equal(fitted.argmax(-1)[has], best[has])
    assert torch.equal(logits.param.detach()[~has], torch.zeros_like(logits.param)[~has])  # no choice, no fit


def test_peer_ppo_raises_the_log_prob_of_a_slot_choice_with_positive_advantage_only_at_that_slot():
    from agents.training import Critic, PeerPPOLoss

    n, a, p, t = 4, 2, 3, 3
    obs = _toy_obs(n, a, p, t, seed=4)
    obs[2][:] = 1
    obs[3][:] = 1
    logits = FreeLogits(n, a, p, t)
    critic = Critic(t, p, outputs=p)
    for prm in critic.parameters():
        torch.nn.init.zeros_(prm)
    loss = PeerPPOLoss(logits, critic, clip=0.2, entropy_coeff=0.0)
    choice = torch.zeros(n, a, p, dtype=torch.long)
    reward = torch.zeros(n, a, p)
    reward[:, :, 0] = 1.0  # slot 0's choice paid off, the others did not
    reward[:, :, 1:] = -1.0
    old = loss.log_prob(obs, choice).detach()
    loss(obs, choice, old, reward)["loss_objective"].backward()
    g = logits.param.grad  # descending: -grad
    assert (g[:, :, 0, 0] < 0).all() and (g[:, :, 1:, 0] > 0).all()


def test_team_option_values_charge_the_scene_for_the_air_bytes_an_option_adds():
    from tensordict import TensorDict

    from agents.training import option_values

    gain = torch.tensor([[0.10, 0.05, 0.0]])
    sent = torch.tensor([[2e4, 1e4, 0.0]])
    air = torch.tensor([[5e3, 0.0, 0.0]])  # the second option's cells go on the air for others anyway
    info = TensorDict({"option_gain": gain, "option_bytes": sent, "option_air": air}, batch_size=[1])
    assert torch.allclose(option_values(info, 2.0, 1e6), gain - 2.0 * sent / 1e6)
    assert torch.allclose(option_values(info, 2.0, 1e6, team_size=5), gain - 5 * 2.0 * air / 1e6)
    no_air = TensorDict({"option_gain": gain, "option_bytes": sent}, batch_size=[1])
    assert torch.allclose(option_values(no_air, 2.0, 1e6, team_size=5), gain - 5 * 2.0 * sent / 1e6)


def test_option_credit_on_a_shared_channel_reports_each_options_added_air_bytes(small_overrides):
    over = {**small_overrides, "channel": {"mode": "shared", "rate_mbps": 6.0}}
    env = hc.parallel_env("v2xr", reward={"option_credit": True, "team": True}, **over)
    env.reset(seed=0, options={"episode": 0})
    rng = np.random.default_rng(0)
    from hydracollab_env.decision.actions import random_actions

    seen = 0.0
    for _ in range(3):
        _, _, _, _, info = env.step(random_actions(env, rng))
        for a in env.possible_agents:
            air, sent = info[a]["option_air"], info[a]["option_bytes"]
            assert air.shape == sent.shape == (env.unwrapped.n_peers, env.unwrapped.n_types + 1)
            assert (air >= 0).all() and (air <= sent + 1e-9).all() and (air[:, -1] == 0).all()
            seen += (air < sent - 1e-9).sum()  # multicast: some options share cells with other receivers
    assert seen > 0
