"""The shipped gates work right after install and keep the paper's claim on the test split."""

from pathlib import Path

import pytest

import baselines
import hydracollab_env as hc
from agents import checkpoint as ckpt
from hydracollab_env.evaluation import evaluate

SHIPPED = sorted((Path(__file__).resolve().parents[2] / "checkpoints" / "v2xr").glob("*.pt"))


def test_every_shipped_gate_loads_and_records_how_it_was_made():
    assert SHIPPED, "no shipped gate under checkpoints/v2xr"
    for path in SHIPPED:
        model, meta = ckpt.load(path, {"n_types": 3, "n_peers": 4, "height": 32, "width": 128})
        assert meta["command"].startswith("python scripts/train.py") and "seed" in meta and "test" in meta
        assert path.with_suffix(".json").exists()


@pytest.mark.slow
def test_a_shipped_gate_matches_where2comms_best_ap_at_half_its_bytes():
    env = hc.parallel_env("v2xr", scene={"mode": "replay", "split": "test"})
    w2c = [evaluate(env, baselines.make_for(env, "where2comm", threshold=t), 3) for t in (0.1, 0.3)]
    best = max(w2c, key=lambda r: r.ap[0.7])
    gates = [evaluate(env, baselines.make_for(env, "csa_gate", checkpoint=str(p)), 3) for p in SHIPPED]
    assert any(g.ap[0.7] >= best.ap[0.7] and g.bytes_per_frame <= 0.5 * best.bytes_per_frame for g in gates)
