"""getting_started.md's "Your gate on the plot", run as written (with tiny banks): train a gate, ship it,
sweep it beside the rules with ``pareto --gates``; ``--ship`` never replaces a file unasked."""

import csv
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
PAGE = ROOT / "docs" / "getting_started.md"
TINY = {
    "train": ["--total-frames", "20", "--frames-per-batch", "10", "--num-envs", "2", "--max-cycles", "5",
              "--bank-episodes", "2", "--eval-every", "1", "--eval-episodes", "1"],
    "pareto": ["--max-cycles", "4", "--bank-episodes", "2", "--episodes", "1", "--policies", "no_comm,fixed_gate"],
}  # fmt: skip


def documented_commands() -> list:
    """The ``hydracollab`` command lines of the page's "Your gate on the plot" section, in order."""
    body = PAGE.read_text().split("\n## Your gate on the plot\n", 1)[1].split("\n## ", 1)[0]
    return [shlex.split(line.split("#")[0]) for line in re.findall(r"^\s*(hydracollab .+)$", body, flags=re.M)]


def hydracollab(args: list, cwd: Path) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(ROOT / "scripts" / "commands.py"), *args, "--no-progress"]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=900)


def test_the_documented_commands_train_ship_and_plot_your_gate(tmp_path):
    commands = documented_commands()
    assert [c[:2] for c in commands] == [["hydracollab", "train"], ["hydracollab", "pareto"]]
    for cmd in commands:
        out = hydracollab(cmd[1:] + TINY[cmd[1]], tmp_path)
        assert out.returncode == 0, out.stderr[-2000:]
        if cmd[1] == "train":
            assert "hydracollab pareto --gates runs/mine/gates/gamma_1.pt" in out.stdout
    shipped = tmp_path / "runs" / "mine" / "gates" / "gamma_1.pt"
    assert shipped.is_file() and shipped.with_suffix(".json").is_file()
    rows = list(csv.DictReader((tmp_path / "out" / "mine" / "results.csv").open()))
    gates = [r for r in rows if r["policy"] == "csa_gate"]
    assert [r["param"] for r in gates] == ["checkpoint=runs/mine/gates/gamma_1.pt"]  # no shipped gate: --policies
    assert 0 <= float(gates[0]["ap@0.7"]) <= 1
    assert "runs/mine/gates/gamma_1.pt" in (tmp_path / "out" / "mine" / "tables.md").read_text()
    assert (tmp_path / "out" / "mine" / "pareto.png").stat().st_size > 10_000

    # --ship into a folder that holds the gate: refused before any work, the file untouched
    before = shipped.read_bytes()
    again = hydracollab(["train", "--out", "runs/other", "--ship", "runs/mine/gates", *TINY["train"]], tmp_path)
    assert again.returncode == 2 and "--force" in again.stderr
    assert "would replace runs/mine/gates/gamma_1.pt" in again.stderr
    assert shipped.read_bytes() == before and not (tmp_path / "runs" / "other" / "gamma_1").exists()


def test_gates_takes_files_and_folders_and_leaves_out_a_gate_of_another_preset(tmp_path):
    bad = hydracollab(["pareto", "--gates", "nowhere", "--out", "o"], tmp_path)
    assert bad.returncode == 2 and "--gates nowhere: expected a gate file (.pt) or a folder" in bad.stderr
    (tmp_path / "g").mkdir()
    shutil.copy(ROOT / "agents" / "checkpoints" / "uav" / "gamma_1.pt", tmp_path / "g" / "uav_gate.pt")
    shutil.copy(ROOT / "agents" / "checkpoints" / "v2xr" / "gamma_1.pt", tmp_path / "g" / "v2xr_gate.pt")
    out = hydracollab(["pareto", "--quick", "--gates", "g", "--out", "o", *TINY["pareto"]], tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "--gates g/uav_gate.pt left out of the sweep: checkpoint g/uav_gate.pt: made for n_types = 5" in out.stderr
    params = [r["param"] for r in csv.DictReader((tmp_path / "o" / "results.csv").open()) if r["policy"] == "csa_gate"]
    assert params == ["checkpoint=g/v2xr_gate.pt"]
