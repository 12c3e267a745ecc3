"""The layering of DESIGN.md holds: no import circle, and no arrow runs back up.

Every ``import`` statement of the project's modules (function bodies included) is
read with ``ast``; nothing is imported.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hydracollab_env", "agents", "baselines", "scripts")

#: rank of each module, bottom up (DESIGN.md "Layers"); a module imports only its own rank or below
LAYERS = [
    ["hydracollab_env.config", "hydracollab_env.geometry", "hydracollab_env.atomic", "hydracollab_env.numba_cache"],
    ["hydracollab_env.scene", "hydracollab_env.sensors", "hydracollab_env.bev"],
    ["hydracollab_env.perception", "hydracollab_env.comm", "hydracollab_env.masks"],
    ["hydracollab_env.fusion", "hydracollab_env.channel", "hydracollab_env.link"],
    ["hydracollab_env.exchange"],
    ["hydracollab_env.metrics"],
    ["hydracollab_env.state", "hydracollab_env.scoring", "hydracollab_env.actions", "hydracollab_env.frames"],
    ["hydracollab_env.env", "hydracollab_env.render", "hydracollab_env.evaluation"],
    ["hydracollab_env.vector_env", "hydracollab_env.torchrl_native", "hydracollab_env"],
    ["baselines", "agents"],  # and every module of theirs
    ["scripts", "hydracollab_env.demo"],  # entry points
]


def module_names() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def imports_of(name: str, path: Path, known: dict) -> set[str]:
    """Project modules that `name` imports (a package import also names its __init__)."""
    is_pkg = path.name == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
        else:
            continue
        for t in targets:
            if t in ("pareto", "train", "evaluate", "bench", "paper_tables"):  # scripts import one another
                t = f"scripts.{t}"
            if t in known and t != name:
                found.add(t)
                top = t.split(".")[0]
                if top != name.split(".")[0] and top in known:  # entering another package runs its __init__
                    found.add(top)
    return found


def graph() -> dict[str, set[str]]:
    known = module_names()
    return {n: imports_of(n, p, known) for n, p in known.items()}


def rank(name: str) -> int:
    for k, layer in enumerate(LAYERS):
        if name in layer:
            return k
    for k, layer in enumerate(LAYERS):
        if name.split(".")[0] in layer and name.split(".")[0] != "hydracollab_env":
            return k
    raise AssertionError(f"module {name} has no layer in LAYERS: add it where DESIGN.md puts it")


def test_every_module_has_a_layer():
    for name in graph():
        rank(name)


def test_the_import_graph_has_no_circle():
    g = graph()
    state: dict[str, int] = {}  # 1 on the stack, 2 done

    def visit(n: str, stack: list) -> None:
        state[n] = 1
        for m in sorted(g[n]):
            assert state.get(m) != 1, f"import circle: {' -> '.join(stack + [n, m])}"
            if m not in state:
                visit(m, stack + [n])
        state[n] = 2

    for n in sorted(g):
        if n not in state:
            visit(n, [])


def test_no_import_runs_back_up_a_layer():
    bad = [(n, m) for n, deps in graph().items() for m in deps if rank(m) > rank(n)]
    assert not bad, f"imports that point up the layers (module -> import): {bad}"


def test_baselines_never_import_agents():
    g = graph()
    assert not [(n, m) for n in g if n.startswith("baselines") for m in g[n] if m.startswith("agents")]


def test_the_checker_sees_a_circle_and_an_upward_arrow(tmp_path):
    # the checker itself: a tiny two-module package with both faults
    known = {"hydracollab_env.config": tmp_path / "config.py", "hydracollab_env.env": tmp_path / "env.py"}
    known["hydracollab_env.config"].write_text("from .env import HydraCollabEnv\n")
    known["hydracollab_env.env"].write_text("def f():\n    from .config import Config\n")
    deps = {n: imports_of(n, p, known) for n, p in known.items()}
    assert deps == {
        "hydracollab_env.config": {"hydracollab_env.env"},
        "hydracollab_env.env": {"hydracollab_env.config"},
    }
    assert rank("hydracollab_env.env") > rank("hydracollab_env.config")
