"""The layering of DESIGN.md holds: no import circle, and no arrow runs back up.

Every ``import`` statement of the project's modules (function bodies included) is
read with ``ast``; nothing is imported.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hydracollab_env", "agents", "baselines", "scripts")
SCRIPT_MODULES = ("pareto", "train", "evaluate", "bench", "paper_tables", "cli", "task_runner", "fuzz")


def declared_layers() -> list[list[str]]:
    """The layers of ``hydracollab_env/__init__.py``'s docstring, bottom up, as module or
    sub-package names (``k. name, name: what``); then agents and baselines, then the scripts."""
    doc = ast.get_docstring(ast.parse((ROOT / "hydracollab_env" / "__init__.py").read_text()))
    rows = re.findall(r"^(\d+)\. ([^:]+):?", doc, flags=re.M)
    assert [int(k) for k, _ in rows] == list(range(len(rows))), f"layers must be numbered 0, 1, ...: {rows}"
    layers = []
    for _, names in rows:
        words = [w.strip() for w in names.replace(" and ", ", ").split(",")]
        layers.append([f"hydracollab_env.{w}" for w in words if w and " " not in w])
    layers[-1].append("hydracollab_env")  # the package's entry points
    return layers + [["baselines", "agents"], ["scripts", "baselines.demo"]]


LAYERS = declared_layers()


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
            if t in (
                "pareto",
                "train",
                "evaluate",
                "bench",
                "paper_tables",
                "cli",
                "task_runner",
            ):  # scripts import one another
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
    """A module's layer: its own entry, else its sub-package's, else its top package's."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        prefix = ".".join(parts[:n])
        for k, layer in enumerate(LAYERS):
            if prefix in layer and (prefix != "hydracollab_env" or name == prefix):
                return k
    raise AssertionError(f"module {name} has no layer: name it in hydracollab_env/__init__.py's layer list")


def test_every_module_has_a_layer():
    for name in graph():
        rank(name)


def test_each_sub_package_names_its_declared_layer():
    for k, layer in enumerate(LAYERS[:-2]):
        for name in layer:
            init = ROOT / name.replace(".", "/") / "__init__.py"
            if name != "hydracollab_env" and init.exists():
                doc = ast.get_docstring(ast.parse(init.read_text())) or ""
                short = name.rpartition(".")[2]
                assert doc.startswith(f"Layer {k}, {short}:"), f"{init} must open with 'Layer {k}, {short}:'"


def test_the_declared_layers_follow_the_data_flow():
    order = [n.rpartition(".")[2] for layer in LAYERS[:-2] for n in layer]
    flow = ["config", "world", "sensing", "comm", "decision", "reward", "envs", "evaluation"]
    assert [n for n in order if n in flow] == flow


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
    env = "hydracollab_env.envs.pettingzoo_env"
    known = {"hydracollab_env.config": tmp_path / "config.py", env: tmp_path / "env.py"}
    known["hydracollab_env.config"].write_text("from .envs.pettingzoo_env import HydraCollabEnv\n")
    known[env].write_text("def f():\n    from ..config import Config\n")
    deps = {n: imports_of(n, p, known) for n, p in known.items()}
    assert deps == {
        "hydracollab_env.config": {env},
        env: {"hydracollab_env.config"},
    }
    assert rank(env) > rank("hydracollab_env.config")
