"""A plain (not editable) install works from any folder: the shipped gates travel as package data, and
the installed ``hydracollab`` command runs the scripts."""

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # the slow tier (python -m pytest -m slow): script runs, claims, install
ROOT = Path(__file__).resolve().parents[1]
SKIP = shutil.ignore_patterns(
    ".git", ".venv", ".ci-venv", ".ci-bm-venv", "site", "__pycache__", "*.egg-info", "build", "dist", "out", "runs"
)

ACT = """
import sys
import numpy as np
import baselines, hydracollab_env as hc, agents
assert all(m.__file__.startswith(sys.argv[1]) for m in (hc, agents, baselines)), (hc.__file__, agents.__file__)
env = hc.parallel_env("v2xr", scene={"mode": "replay", "split": "test"})
gate = baselines.make_for(env, "csa_gate")
assert gate.checkpoint == "checkpoints/v2xr/gamma_1.pt", gate.checkpoint
obs, _ = env.reset(seed=0, options={"episode": 0})
acts = gate.act(obs)
assert all(env.action_space(a).contains(act) for a, act in acts.items())
print("requested", int(sum(np.asarray(a["request"]).sum() for a in acts.values())))
"""


GYM = """
import sys
import gymnasium
from gymnasium.utils.env_checker import check_env
env = gymnasium.make("hydracollab_env:hydracollab/V2XR-v1")  # imports the package, then makes: one call
import hydracollab_env as hc
assert hc.__file__.startswith(sys.argv[1]), hc.__file__
check_env(env.unwrapped)
print("checked", *[g.split("/")[1] for g in hc.GYMNASIUM_IDS if gymnasium.spec(g)])
"""


@pytest.mark.slow
def test_a_built_wheel_runs_the_demo_and_loads_the_default_gate_from_an_empty_folder(tmp_path):
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=SKIP)
    dist, target, empty = tmp_path / "dist", tmp_path / "site", tmp_path / "empty"
    empty.mkdir()
    pip = [sys.executable, "-m", "pip", "-q"]
    subprocess.run(
        pip + ["wheel", "--no-deps", "-w", str(dist), str(src)], check=True, capture_output=True, timeout=600
    )
    wheel = next(dist.glob("hydracollab-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    shipped = {"agents/checkpoints/v2xr/gamma_1.pt", "agents/checkpoints/uav/gamma_1.json"}
    assert shipped | {"agents/checkpoints/v2xr_dense/gamma_1.pt", "hydracollab_scripts/pareto.py"} <= set(names)
    subprocess.run(pip + ["install", "--no-deps", "--target", str(target), str(wheel)], check=True, timeout=600)
    env = dict(os.environ, PYTHONPATH=str(target), MPLBACKEND="Agg")
    run = dict(cwd=empty, env=env, check=True, capture_output=True, text=True, timeout=600)
    out = subprocess.run([sys.executable, "-c", ACT, str(target)], **run).stdout
    assert out.startswith("requested ")
    demo = subprocess.run([sys.executable, "-m", "baselines.demo", "--out", "demo.png"], **run).stdout
    assert "AP@0.7" in demo and (empty / "demo.png").stat().st_size > 10_000
    gym = subprocess.run([sys.executable, "-c", GYM, str(target)], **run).stdout
    ids = [f"{n}-v{v}" for v in (1, 2) for n in ("V2XR", "V2XRadar", "UAV", "V2XRDense")]
    assert gym.split() == ["checked", *ids], gym
    command = str(target / "bin" / "hydracollab")
    assert "pareto" in subprocess.run([command, "--help"], **run).stdout
    tiny = ["--max-cycles", "4", "--bank-episodes", "2", "--episodes", "1", "--policies", "no_comm,late_only"]
    subprocess.run([command, "pareto", "--quick", "--out", "p", "--no-progress", *tiny], **run)
    assert "late_only" in (empty / "p" / "tables.md").read_text()
    assert (empty / "p" / "pareto.png").stat().st_size > 10_000
