"""``--ray``: the same rows as the serial run, a killed run resumes, and nothing needs Ray without it."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # the slow tier (python -m pytest -m slow): script runs, claims, install

ROOT = Path(__file__).resolve().parents[2]
SWEEP = ["--max-cycles", "3", "--bank-episodes", "2", "--episodes", "1"]
SWEEP += ["--policies", "no_comm,late_only,fixed_gate,where2comm,hydracollab_rule"]


def pareto(out, *extra, **kw):
    cmd = [sys.executable, "scripts/pareto.py", *SWEEP, "--out", str(out), *extra]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600, check=True, **kw)


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    pareto(out)
    return (out / "results.csv").read_text()


@pytest.mark.claims
def test_ray_local_gives_the_serial_rows_and_numbers(serial, tmp_path):
    pytest.importorskip("ray")
    pareto(tmp_path, "--ray", "local")
    assert (tmp_path / "results.csv").read_text() == serial
    assert serial.count("\n") > 10  # a sweep, not one point


@pytest.mark.claims
def test_a_killed_ray_run_resumes_without_losing_or_duplicating_a_row(serial, tmp_path):
    pytest.importorskip("ray")
    cmd = [sys.executable, "scripts/pareto.py", *SWEEP, "--out", str(tmp_path), "--ray", "local"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    csv = tmp_path / "results.csv"
    deadline = time.time() + 300
    while proc.poll() is None and time.time() < deadline and (not csv.exists() or csv.read_text().count("\n") < 4):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the driver and the Ray processes it started
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    partial = csv.read_text().splitlines()
    assert 1 < len(partial) < serial.count("\n")
    pareto(tmp_path, "--ray", "local")
    assert csv.read_text() == serial


def test_without_ray_installed_ray_flag_names_the_extra(tmp_path):
    blocker = (
        "import sys, runpy; sys.modules['ray'] = None; sys.argv = ['scripts/pareto.py', *sys.argv[1:]];"
        " sys.path.insert(0, 'scripts'); runpy.run_path('scripts/pareto.py', run_name='__main__')"
    )
    r = subprocess.run(
        [sys.executable, "-c", blocker, *SWEEP, "--out", str(tmp_path), "--ray", "local"],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert r.returncode != 0 and 'pip install -e ".[ray]"' in r.stderr


def test_the_scripts_and_packages_do_not_import_ray_without_the_flag():
    # train.py is left out: torchrl's collectors import Ray themselves when it is installed
    code = (
        "import sys; sys.path.insert(0, 'scripts');"
        " import hydracollab_env, baselines, agents, pareto, paper_tables, bench, evaluate, task_runner;"
        " print('ray' in sys.modules)"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300, check=True)
    assert r.stdout.strip() == "False"


@pytest.mark.parametrize("script", ["pareto", "paper_tables", "train", "evaluate", "bench"])
def test_every_script_runs_without_ray_installed(script):
    blocker = (
        f"import sys, runpy; sys.modules['ray'] = None; sys.argv = ['scripts/{script}.py', '--help'];"
        f" sys.path.insert(0, 'scripts'); runpy.run_path('scripts/{script}.py', run_name='__main__')"
    )
    r = subprocess.run([sys.executable, "-c", blocker], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "--ray" in r.stdout or script in ("evaluate", "bench")


@pytest.mark.claims
def test_paper_tables_on_ray_gives_the_serial_rows(tmp_path):
    pytest.importorskip("ray")
    args = ["scripts/paper_tables.py", "--quick", "--presets", "v2x_radar", "--max-cycles", "2"]
    args += ["--bank-episodes", "1", "--episodes", "1"]
    for name, extra in (("serial", []), ("ray", ["--ray", "local"])):
        subprocess.run(
            [sys.executable, *args, "--out", str(tmp_path / name), *extra],
            cwd=ROOT, capture_output=True, text=True, timeout=600, check=True,
        )  # fmt: skip
    assert (tmp_path / "ray" / "rows.csv").read_text() == (tmp_path / "serial" / "rows.csv").read_text()
