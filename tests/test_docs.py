"""The README and the docs site: sizes, links, and every code block runs as written."""

from __future__ import annotations

import importlib.util
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = sorted(p for p in (ROOT / "docs").glob("*.md"))


def blocks(text: str, lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", text, flags=re.S)


def titled_files(text: str) -> dict[str, str]:
    """The code of every block titled as a file (```python title="my_world.py"), joined per file in page order."""
    out: dict[str, str] = {}
    for name, code in re.findall(r'```python title="([^"]+)"\n(.*?)```', text, flags=re.S):
        out[name] = out.get(name, "") + code + "\n"
    return out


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
    """Blocks titled as a file make that file first (a user's module beside the code that uses it)."""
    text = page.read_text()
    for name, code in titled_files(text).items():
        (tmp_path / name).write_text(code)
    done = run_code("\n".join(blocks(text, "python")), tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]


@pytest.mark.slow
def test_make_your_own_runs_the_users_world_through_the_command_lines(tmp_path):
    """docs/make_your_own.md's commands, as written, from the folder of its my_world.py: the installed
    `hydracollab` command of this interpreter's environment."""
    text = (ROOT / "docs" / "make_your_own.md").read_text()
    for name, code in titled_files(text).items():
        (tmp_path / name).write_text(code)
    (block,) = blocks(text, "bash")
    command = Path(sys.executable).parent / "hydracollab"
    for line in block.strip().splitlines():
        assert line.startswith("hydracollab "), line
        done = subprocess.run(
            [str(command), *shlex.split(line)[1:]], cwd=tmp_path, capture_output=True, text=True, timeout=1200
        )
        assert done.returncode == 0, done.stderr[-3000:]
    rows = (tmp_path / "runs" / "rush_hour" / "results.csv").read_text().splitlines()
    assert len(rows) > 2 and "where2comm" in "\n".join(rows)
    assert (tmp_path / "runs" / "rush_hour_gate" / "gamma_1" / "gate.pt").is_file()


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
