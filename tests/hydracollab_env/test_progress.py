"""Progress bars: off where the caller says so, and off everywhere with TQDM_DISABLE=1 (also set after
tqdm's import, as ``--no-progress`` does), because every bar is ``progress.progress_bar``."""

import ast
from pathlib import Path

from hydracollab_env.progress import progress_bar

ROOT = Path(__file__).resolve().parents[2]


def test_a_bar_is_on_by_default_off_when_asked_and_off_under_tqdm_disable(monkeypatch):
    monkeypatch.delenv("TQDM_DISABLE", raising=False)
    assert not progress_bar(range(3)).disable
    assert progress_bar(range(3), progress=False).disable
    monkeypatch.setenv("TQDM_DISABLE", "1")
    assert progress_bar(range(3)).disable and progress_bar(range(3), progress=False).disable
    assert list(progress_bar(range(3))) == [0, 1, 2]  # a disabled bar still iterates


def test_no_code_but_progress_py_makes_a_tqdm_bar_or_passes_its_disable():
    offenders = []
    for top in ("hydracollab_env", "agents", "baselines", "scripts", "examples"):
        for path in (ROOT / top).rglob("*.py"):
            if path.name == "progress.py":
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                if not isinstance(node, ast.Call):
                    continue
                name = getattr(node.func, "id", getattr(node.func, "attr", ""))
                if name == "tqdm" or any(k.arg == "disable" for k in node.keywords):
                    offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not offenders, f"a bar that ignores TQDM_DISABLE; use progress.progress_bar(progress=...): {offenders}"
