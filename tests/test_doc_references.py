"""Docs that cannot drift: every dotted code reference in the docs, the README and the docstrings
resolves against the code, and what the docs say about the registry (presets, ids) is the registry's.

A reference is an inline code span ``a.b.c`` (docs, README) or a Sphinx role ``:func:`a.b``` (a
docstring) whose first name is a module of the project (by any dotted tail of its path, e.g.
``channel_beside`` or ``comm.fusion``), a config section, or a name the package exports (``Config``).
It resolves when some such module (or exported object) has the attributes that follow, or when it is a
config key of a preset (``channel.rate_mbps``); a docstring's bare name may also be its own module's
or a class's there. Links are checked by tests/test_docs.py.
"""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
import re
import sys
from pathlib import Path

import pytest

import agents
import baselines
import hydracollab_env as hc
from hydracollab_env.scenarios import PRESETS, make_config

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))  # the scripts import one another by bare names
PAGES = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
CODE = sorted(p for top in ("hydracollab_env", "agents", "baselines", "scripts") for p in (ROOT / top).rglob("*.py"))
SPAN = re.compile(r"`([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)+)(?:\(\))?`")
ROLE = re.compile(r":(?:func|class|mod|meth|data|attr|obj):`~?([A-Za-z_][\w.]*)`")
FILES = (".py", ".md", ".pt", ".json", ".csv", ".png", ".npz", ".toml", ".yml", ".txt", ".gif")


def project_modules() -> set:
    out = {"hydracollab_env", "agents", "baselines"} | {p.stem for p in (ROOT / "scripts").glob("*.py")}
    for pkg in (hc, agents, baselines):
        out |= {m.name for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + ".")}
    return out


MODULES = project_modules()
TAILS: dict = {}  # every dotted tail of a module path -> the modules it names
for _full in MODULES:
    _parts = _full.split(".")
    for _k in range(len(_parts)):
        TAILS.setdefault(".".join(_parts[_k:]), set()).add(_full)
CONFIG = make_config("v2xr")
SECTIONS = {f.name for f in dataclasses.fields(CONFIG)}
EXPORTS = {n for n in dir(hc) if not n.startswith("_") and isinstance(getattr(hc, n), type)}
FIRST_NAMES = {t.split(".")[0] for t in TAILS} | SECTIONS | EXPORTS


def has_path(obj, names: list) -> bool:
    for name in names:
        fields = getattr(obj, "__dataclass_fields__", {})
        if isinstance(obj, dict) and name in obj:
            obj = obj[name]
        elif hasattr(obj, name):
            obj = getattr(obj, name)
        elif name in fields:  # a dataclass field without a class-level default
            return names[-1] == name
        else:
            return False
    return True


def resolves(ref: str) -> bool:
    """Whether `ref` is a config key path of v2xr, or a project module / export with that attribute path."""
    parts = ref.split(".")
    if parts[0] in SECTIONS and has_path(CONFIG, parts):
        return True
    if parts[0] in EXPORTS and has_path(getattr(hc, parts[0]), parts[1:]):
        return True
    for k in range(len(parts), 0, -1):
        for module in sorted(TAILS.get(".".join(parts[:k]), ())):
            try:
                obj = importlib.import_module(module)
            except ImportError:  # an optional extra (ray) the checkout lacks
                continue
            if has_path(obj, parts[k:]):
                return True
    return False


def page_references(path: Path) -> list:
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)  # code blocks run in tests/test_docs.py
    return [r for r in SPAN.findall(text) if r.split(".")[0] in FIRST_NAMES and not r.endswith(FILES)]


def module_of(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    parts = parts[1:] if parts[0] == "scripts" else parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def docstring_resolves(path: Path, ref: str) -> bool:
    if resolves(ref) or resolves(f"{module_of(path)}.{ref}"):
        return True
    if "." in ref:
        return False
    module = importlib.import_module(module_of(path))
    return any(has_path(v, [ref]) for v in vars(module).values() if isinstance(v, type))  # a method, a field


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_code_reference_of_a_page_resolves(page):
    bad = sorted({r for r in page_references(page) if not resolves(r)})
    assert not bad, f"{page.name}: references that name nothing in the code: {bad}"


def test_every_docstring_role_resolves():
    bad = sorted({f"{p.relative_to(ROOT)}: {r}" for p in CODE for r in ROLE.findall(p.read_text())
                  if not docstring_resolves(p, r)})  # fmt: skip
    assert not bad, f"docstring references that name nothing: {bad}"


def test_the_checker_finds_drift():
    assert resolves("channel.rate_mbps") and resolves("channel_beside.marginal_air")
    assert resolves("Config.feature_types") and resolves("comm.geometry.comm_geometry")
    assert not resolves("channel.marginal_air") and not resolves("channel.schedule_features_alongside")
    assert not resolves("state.FrameState") and not resolves("geometry.rotated_iou")


def test_the_readme_and_getting_started_name_every_preset_and_its_ids():
    readme = (ROOT / "README.md").read_text()
    words = {2: "Two", 3: "Three", 4: "Four", 5: "Five", 6: "Six"}
    assert f"{words[len(PRESETS)]} presets" in readme
    ids = [g.split("/")[1] for g, s in hc.GYMNASIUM_IDS.items() if g.endswith("-v1") and s in PRESETS]
    for preset in PRESETS:
        assert f"`{preset}`" in readme, preset
    for gid in ids:
        assert gid in readme, gid
    start = (ROOT / "docs" / "getting_started.md").read_text()
    for preset in PRESETS:
        assert f"`{preset}`" in start, f"getting_started.md names no {preset}"
    for gid in ids:
        assert f"hydracollab/{gid}" in start, gid
