"""CI's tiers (.ci/run): the claims tier runs when what it reads changed since its recorded pass
(.ci/claims_inputs.py), and every claims test is a slow one, so ``-m slow`` still runs everything
the fast tier leaves out."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def git(repo: Path, *args: str) -> None:
    subprocess.run(["git", *args], cwd=repo, check=True, capture_output=True)


@pytest.fixture
def repo(tmp_path) -> Path:
    """A git repository with the hashing script, a module, a test and prose."""
    (tmp_path / ".ci").mkdir()
    shutil.copy(ROOT / ".ci" / "claims_inputs.py", tmp_path / ".ci" / "claims_inputs.py")
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "mod.py").write_text("X = 1\n")
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "page.md").write_text("# prose\n")
    (tmp_path / "README.md").write_text("# readme\n")
    git(tmp_path, "init", "-q")
    git(tmp_path, "add", ".")
    return tmp_path


def inputs(repo: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(repo / ".ci" / "claims_inputs.py"), *args], cwd=repo, capture_output=True, text=True
    )


def test_the_claims_tier_is_skipped_only_while_its_inputs_hash_to_the_recorded_pass(repo):
    assert inputs(repo, "--check").returncode == 1  # no stamp: run the tier
    assert inputs(repo, "--stamp", "12", "34").returncode == 0
    stamp = json.loads((repo / ".ci" / "claims-verified.json").read_text())
    assert stamp["passed"] == 12 and stamp["seconds"] == 34 and stamp["files"] == 2  # the script and the module
    assert inputs(repo, "--check").returncode == 0
    (repo / "docs" / "page.md").write_text("# prose, edited\n")
    (repo / "README.md").write_text("# readme, edited\n")
    assert inputs(repo, "--check").returncode == 0  # prose is not read by any claim
    (repo / "pkg" / "mod.py").write_text("X = 2\n")  # an uncommitted edit of code counts
    assert inputs(repo, "--check").returncode == 1
    (repo / "pkg" / "mod.py").write_text("X = 1\n")
    assert inputs(repo, "--check").returncode == 0
    (repo / "pkg" / "new.py").write_text("Y = 1\n")
    git(repo, "add", "pkg/new.py")  # a new tracked file counts
    assert inputs(repo, "--check").returncode == 1
    (repo / ".ci" / "claims-verified.json").write_text("{not json")
    assert inputs(repo, "--check").returncode == 1  # an unreadable stamp verifies nothing


def test_a_renamed_input_is_a_changed_input(repo):
    inputs(repo, "--stamp", "1", "1")
    git(repo, "mv", "pkg/mod.py", "pkg/other.py")
    assert inputs(repo, "--check").returncode == 1


@pytest.mark.slow
def test_every_claims_test_is_slow_so_the_per_submission_tiers_leave_them_out():
    def collected(marks: str) -> set:
        out = subprocess.run(
            [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", "-m", marks],
            cwd=ROOT, capture_output=True, text=True, timeout=600,
        )  # fmt: skip
        return {line for line in out.stdout.splitlines() if "::" in line}

    assert not collected("claims and not slow")  # the fast tier and `slow and not claims` leave every one out
    claims = collected("claims")
    assert len(claims) > 50, len(claims)
    for heavy in ("test_a_fresh_pareto_quick_reproduces", "test_no_write_into_a_handout", "test_bench_json_reports"):
        assert any(heavy in c for c in claims), heavy
