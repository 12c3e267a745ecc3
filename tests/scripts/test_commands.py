"""The installed ``hydracollab`` command (scripts/commands.py): a sub-command for every script, each
the script's own main; ``--no-progress`` and TQDM_DISABLE turn every bar off."""

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))

import commands  # noqa: E402

NOT_COMMANDS = {"commands", "cli", "run_folder", "task_runner", "spec_page"}  # helpers; spec_page writes docs/


def script_mains() -> set:
    """The scripts that define a module-level main() (their stem)."""
    out = set()
    for path in (ROOT / "scripts").glob("*.py"):
        tree = ast.parse(path.read_text())
        if any(isinstance(n, ast.FunctionDef) and n.name == "main" for n in tree.body):
            out.add(path.stem)
    return out


def test_every_script_with_a_main_is_a_command_and_every_command_a_script():
    assert {mod for mod, _ in commands.COMMANDS.values()} == script_mains() - NOT_COMMANDS
    for name, (mod, what) in commands.COMMANDS.items():
        assert (ROOT / "scripts" / f"{mod}.py").is_file() and what
        assert name == mod.replace("_study", "").replace("_", "-") or name == mod.replace("_", "-")


def test_every_command_script_offers_no_progress():
    for mod, _ in commands.COMMANDS.values():
        assert "add_progress_argument(ap)" in (ROOT / "scripts" / f"{mod}.py").read_text(), mod


def test_the_package_lists_every_package_on_disk_and_the_command():
    import tomllib

    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    listed = set(meta["tool"]["setuptools"]["packages"])
    on_disk = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for top in ("hydracollab_env", "agents", "baselines")
        for p in (ROOT / top).rglob("__init__.py")
    }
    assert listed == on_disk | {"hydracollab_scripts"}
    assert meta["tool"]["setuptools"]["package-dir"] == {"hydracollab_scripts": "scripts"}
    assert meta["project"]["scripts"] == {"hydracollab": "hydracollab_scripts.commands:main"}


def hydracollab(*args, **env):
    cmd = [sys.executable, str(ROOT / "scripts" / "commands.py"), *args]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300, env={**os.environ, **env})


def test_help_lists_every_command_and_an_unknown_one_is_a_usage_error():
    out = hydracollab("--help")
    assert out.returncode == 0 and all(name in out.stdout for name in commands.COMMANDS)
    bad = hydracollab("paretto")
    assert bad.returncode == 2 and "unknown command 'paretto'" in bad.stderr and "pareto" in bad.stderr


@pytest.mark.slow
def test_a_command_is_its_scripts_main_with_its_own_usage_errors():
    out = hydracollab("pareto", "--episodes", "0")
    assert out.returncode == 2
    assert "hydracollab pareto: error: argument --episodes" in out.stderr


@pytest.mark.slow
@pytest.mark.parametrize("flag, env", [("--no-progress", {}), ("", {"TQDM_DISABLE": "1"})])
def test_no_progress_and_tqdm_disable_silence_every_bar(flag, env):
    tiny = ["--set", "episode.max_cycles=2", "--set", 'scene.bank_episodes={"train": 1, "test": 1}']
    args = ["evaluate", "--policy", "no_comm", "--episodes", "1", *tiny]
    on = hydracollab(*args)
    off = hydracollab(*args, *([flag] if flag else []), **env)
    assert on.returncode == 0 and off.returncode == 0, off.stderr
    assert "it/s" in on.stderr or "%|" in on.stderr  # the bars, where nothing turns them off
    assert "%|" not in off.stderr and "it/s" not in off.stderr
    assert off.stdout == on.stdout  # the same result
