"""The batched adaptive masks equal their plain per-agent loop."""

import numpy as np

import hydracollab_env as hc
from hydracollab_env.masks import adaptive_regions, adaptive_regions_reference


def test_batched_adaptive_regions_equal_the_plain_loop_for_every_agent(small_overrides):
    over = {**small_overrides, "agents": {"per_agent_suites": {"cav_1": ["lidar"], "rsu_0": ["radar"]}}}
    venv = hc.vector_env("v2xr", num_envs=2, **over)
    obs, _ = venv.reset(seed=0, options={"episode": [0, 2]})
    rng = np.random.default_rng(1)
    for threshold, smooth in ((0.3, True), (0.1, False), (0.6, True)):
        request = rng.random(obs["peer_mask"].shape + (venv.n_types,)) < 0.4  # (B, A, P, T)
        batch = adaptive_regions(obs, request, threshold, smooth)
        assert batch.shape == obs["peers"].shape[:3] + venv.grid_shape
        for b in range(2):
            for a in range(venv.n_agents):
                one = {k: v[b, a] for k, v in obs.items()}
                want = adaptive_regions_reference(one, request[b, a], threshold, smooth)
                assert np.array_equal(batch[b, a], want)
                assert np.array_equal(adaptive_regions(one, request[b, a], threshold, smooth), want)
        assert (batch == 2).any() and (batch == 1).any()  # both codes occur: the comparison is not vacuous


def test_compiled_gaussian_smoothing_equals_its_numpy_twin_bit_for_bit():
    from hydracollab_env.masks import gaussian_smooth, gaussian_smooth_reference

    rng = np.random.default_rng(0)
    for shape in [(32, 128), (3, 4, 32, 128), (7, 5, 9), (2, 1, 3)]:
        x = rng.random(shape).astype(np.float32)
        for a in (x, x > 0.5):
            got = gaussian_smooth(a)
            assert got.dtype == np.float64 and np.array_equal(got, gaussian_smooth_reference(a)), shape
