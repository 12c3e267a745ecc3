"""Every script in examples/ runs as written (tiny step counts) and prints what it says it prints."""

import os
import re
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # the slow tier (python -m pytest -m slow): script runs, claims, install

ROOT = Path(__file__).resolve().parents[2]


MAX_RSS_MB = 2048  # what --quick may use (the researcher's path: a smoke run of <= 60 s and <= 2 GB)


def run(script: str, *args: str, python: str = sys.executable) -> str:
    """``python examples/<script> --quick`` (the docstring's smoke command; `args` only where a test says
    why) -> its stdout; it must exit 0 within its peak-memory allowance (the child's own max RSS)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        p = subprocess.Popen([python, str(ROOT / "examples" / script), "--quick", *args], stdout=out, stderr=err,
                             text=True, cwd=ROOT, env=env)  # fmt: skip
        timer = threading.Timer(600, p.kill)
        timer.start()
        _, status, usage = os.wait4(p.pid, 0)  # this child's own resource use
        timer.cancel()
        p.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0), err.seek(0)
        stdout, stderr = out.read(), err.read()
    assert p.returncode == 0, stderr[-3000:]
    assert usage.ru_maxrss / 1024 <= MAX_RSS_MB, f"{script} --quick peaked at {usage.ru_maxrss / 1024:.0f} MB"
    return stdout


def smoke_command(script: str) -> str:
    """The example's documented smoke command (its docstring's ``--quick`` line)."""
    text = (ROOT / "examples" / script).read_text()
    return re.search(r"^\s*(python examples/\S+ --quick[^#\n]*?)\s*(#|$)", text, re.M).group(1)


@pytest.mark.slow
def test_sb3_ppo_ego_trains_and_compares_on_paired_episodes():
    out = run("sb3_ppo_ego.py")
    rows = dict(re.findall(r"^(PPO \(options\)|random options|Where2comm)\s+(-?\d\.\d{4})", out, re.M))
    assert set(rows) == {"PPO (options)", "random options", "Where2comm"}
    assert all(-1.0 <= float(v) <= 1.0 for v in rows.values())
    assert re.search(r"random options.*\[[+-]\d\.\d{4}, [+-]\d\.\d{4}\]", out)


@pytest.mark.slow
def test_sb3_dqn_ego_learns_on_the_joint_action_and_compares_on_paired_episodes():
    out = run("sb3_dqn_ego.py")
    rows = dict(re.findall(r"^(DQN \(joint\)|random joint|Where2comm)\s+(-?\d\.\d{4})", out, re.M))
    assert set(rows) == {"DQN (joint)", "random joint", "Where2comm"}
    assert all(-1.0 <= float(v) <= 1.0 for v in rows.values())
    assert re.search(r"random joint.*\[[+-]\d\.\d{4}, [+-]\d\.\d{4}\]", out)


@pytest.mark.slow
def test_supersuit_shared_policy_runs_one_policy_for_every_agent():
    out = run("supersuit_shared_policy.py")
    m = re.search(r"(\d+) agents, one shared policy: mean reward (-?\d\.\d{4})", out)
    assert m and int(m.group(1)) == 5 and 0.0 <= float(m.group(2)) <= 1.0


@pytest.mark.slow
def test_torchrl_mappo_trains_one_iteration_as_written():
    out = run("torchrl_mappo.py")
    m = re.search(r"iteration 0: mean reward (-?\d\.\d{4}), 20 frames", out)
    assert m, out


@pytest.mark.slow
def test_custom_policy_is_registered_and_compared_with_where2comm():
    out = run("custom_policy.py")
    assert re.search(r"^ask_lidar\s+0\.\d{4}", out, re.M) and re.search(r"^where2comm\s+0\.\d{4}", out, re.M)
    assert "ask_lidar - where2comm, AP@0.7" in out


def test_every_example_has_a_test_here_and_a_help():
    examples = sorted(p.name for p in (ROOT / "examples").glob("*.py"))
    source = Path(__file__).read_text()
    assert examples and all(f'"{name}"' in source for name in examples)
    for name in examples:
        text = (ROOT / "examples" / name).read_text()
        assert "argparse" in text and '"""' in text.split("\n")[0], name
        assert smoke_command(name) == f"python examples/{name} --quick", name  # --quick alone is the smoke run


BENCHMARL_PYTHON = os.environ.get("HYDRACOLLAB_BENCHMARL_PYTHON")  # a venv with BenchMARL (.ci/run makes one)


@pytest.mark.skipif(not BENCHMARL_PYTHON, reason="needs HYDRACOLLAB_BENCHMARL_PYTHON: BenchMARL pins torchrl<0.12")
def test_benchmarl_mappo_trains_on_the_task_as_written():
    out = run("benchmarl_mappo.py", python=BENCHMARL_PYTHON)
    m = re.search(r"(\d+) frames in (\d+) iterations, last mean return (-?\d+\.\d+)", out)
    assert m and int(m.group(1)) == 80 and int(m.group(2)) == 2 and float(m.group(3)) > 0, out[-2000:]


@pytest.mark.skipif(not BENCHMARL_PYTHON, reason="needs HYDRACOLLAB_BENCHMARL_PYTHON: BenchMARL pins torchrl<0.12")
def test_benchmarls_joint_action_is_each_slots_option_in_base_o():
    code = (
        "import sys, torch; sys.path.insert(0, 'examples'); from benchmarl_mappo import JointOptions\n"
        "t = JointOptions(4, 4); k = torch.arange(256)\n"
        "opts = t._inv_apply_transform(k)\n"
        "assert opts.shape == (256, 4) and int(opts.min()) == 0 and int(opts.max()) == 3\n"
        "assert torch.equal((opts * torch.tensor([1, 4, 16, 64])).sum(-1), k)  # a bijection\n"
        "assert opts[4 * 3 + 16 * 2].tolist() == [0, 3, 2, 0]\n"
        "print('ok')"
    )
    out = subprocess.run([BENCHMARL_PYTHON, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr[-2000:]
