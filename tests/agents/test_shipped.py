"""The shipped gates work right after install and keep the paper's claim on the test split."""

from pathlib import Path

import pytest

import baselines
import hydracollab_env as hc
from agents import checkpoint as ckpt
from hydracollab_env.config import PRESETS
from hydracollab_env.evaluation import evaluate

CHECKPOINTS = Path(__file__).resolve().parents[2] / "checkpoints"
SHIPPED = sorted((CHECKPOINTS / "v2xr").glob("*.pt"))


@pytest.mark.parametrize("preset", PRESETS)
def test_every_preset_ships_a_gate_that_loads_and_records_how_it_was_made(preset):
    paths = sorted((CHECKPOINTS / preset).glob("*.pt"))
    assert paths, f"no shipped gate under checkpoints/{preset}"
    cfg = hc.make_config(preset)
    dims = {
        "n_types": len(cfg.feature_types),
        "n_peers": len(cfg.agents.names) - 1,
        "height": cfg.bev.height,
        "width": cfg.bev.width,
        "top_k": cfg.gate_top_k,
    }
    for path in paths:
        model, meta = ckpt.load(path, dims)
        assert (
            meta["scenario"] == preset
            and meta["command"].startswith("python scripts/train.py")
            and "seed" in meta
            and "test" in meta
        )
        assert path.with_suffix(".json").exists()


@pytest.mark.slow
def test_a_shipped_gate_matches_where2comms_best_ap_at_half_its_bytes():
    env = hc.parallel_env("v2xr", scene={"mode": "replay", "split": "test"})
    w2c = [evaluate(env, baselines.make_for(env, "where2comm", threshold=t), 3) for t in (0.1, 0.3)]
    best = max(w2c, key=lambda r: r.ap[0.7])
    gates = [evaluate(env, baselines.make_for(env, "csa_gate", checkpoint=str(p)), 3) for p in SHIPPED]
    assert any(g.ap[0.7] >= best.ap[0.7] and g.bytes_per_frame <= 0.5 * best.bytes_per_frame for g in gates)
