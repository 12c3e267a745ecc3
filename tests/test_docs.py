"""The README and the docs site: sizes, links, and every code block runs as written."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = sorted(p for p in (ROOT / "docs").glob("*.md"))


def blocks(text: str, lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", text, flags=re.S)


def section(text: str, heading: str) -> str:
    body = text.split(f"\n{heading}\n", 1)[1]
    return re.split(r"\n#{1,3} ", body, maxsplit=1)[0]


def test_the_readme_is_a_five_minute_read():
    text = README.read_text()
    assert len(text.splitlines()) <= 200
    limits = {"### PettingZoo": 20, "### Gymnasium": 10, "### torchrl": 10}
    for heading, most in limits.items():
        (code,) = blocks(section(text, heading), "python")
        assert len(code.strip().splitlines()) <= most, heading
    assert "issue" not in text.lower()  # the tracker is not the readers'


@pytest.mark.parametrize("path", [README, *PAGES], ids=lambda p: p.name)
def test_relative_links_point_at_files_that_exist(path):
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", path.read_text()):
        if not target.startswith(("http://", "https://")):
            assert (path.parent / target).exists(), f"{path.name}: {target}"


def test_the_readmes_commands_name_scripts_that_exist():
    for block in blocks(README.read_text(), "bash"):
        for script in re.findall(r"python (scripts/\w+\.py)", block):
            assert (ROOT / script).is_file(), script


def run_code(code: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=900)


@pytest.mark.slow
@pytest.mark.parametrize("heading", ["### PettingZoo", "### Gymnasium", "### torchrl"])
def test_every_readme_quickstart_runs_as_written(heading, tmp_path):
    (code,) = blocks(section(README.read_text(), heading), "python")
    done = run_code(code, tmp_path)  # from an empty folder: nothing but the installed package
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip(), "each quickstart prints what it got"


@pytest.mark.slow
@pytest.mark.parametrize("page", [p for p in PAGES if blocks(p.read_text(), "python")], ids=lambda p: p.name)
def test_every_python_block_of_a_docs_page_runs_in_order(page, tmp_path):
    done = run_code("\n".join(blocks(page.read_text(), "python")), tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("mkdocs") is None, reason='needs pip install -e ".[docs]"')
def test_the_site_builds_strict(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    assert (tmp_path / "site" / "spec" / "index.html").is_file()
    assert "parallel_env" in (tmp_path / "site" / "api" / "index.html").read_text()
