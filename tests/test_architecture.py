"""The layering that ``hydracollab_env/__init__.py`` declares holds: no import circle, and no arrow runs back up.

Every ``import`` statement of the project's modules (function bodies included) is
read with ``ast``; nothing is imported.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hydracollab_env", "agents", "baselines", "scripts")
SCRIPT_MODULES = (
    "pareto",
    "train",
    "evaluate",
    "bench",
    "paper_tables",
    "cli",
    "task_runner",
    "fuzz",
    "headroom_study",
)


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
            if t in SCRIPT_MODULES:  # scripts import one another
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


def _calls_and_names(path: Path):
    """(kind, name, enclosing function) of every call, attribute read and subscript store in `path`."""
    tree = ast.parse(path.read_text())
    out = []

    def walk(node, func):
        for child in ast.iter_child_nodes(node):
            f = child.name if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) else func
            if isinstance(child, ast.Call) and isinstance(child.func, ast.Attribute):
                base = child.func.value
                if isinstance(base, ast.Name) and base.id == "spaces":
                    out.append(("space", child.func.attr, f))
            if isinstance(child, ast.Attribute):
                out.append(("attr", child.attr, f))
            if isinstance(child, ast.Name):
                out.append(("name", child.id, f))
            if isinstance(child, ast.BinOp) and isinstance(child.op, ast.Div):
                right = child.right
                rname = right.attr if isinstance(right, ast.Attribute) else getattr(right, "id", None)
                if rname == "byte_scale":
                    out.append(("per_byte_scale", "/", f))
            if isinstance(child, ast.Assign):
                for target in child.targets:
                    while isinstance(target, ast.Subscript):
                        key = target.slice
                        if isinstance(key, ast.Constant) and key.value in ("own", "peer_mask", "available"):
                            out.append(("obs_store", key.value, f))
                        target = target.value
            walk(child, f)

    walk(tree, None)
    return out


def test_each_layout_piece_formula_and_byte_width_is_written_once():
    """One space declaration and observation builder (decision/layout.py; the compact and joint actions'
    spaces in decision/options.py, which owns the option count), one value formula (reward/credit.py), one byte
    width (comm/geometry.py)."""
    layout, core = "hydracollab_env/decision/layout.py", "hydracollab_env/envs/core.py"
    options = "hydracollab_env/decision/options.py"
    found = {"space": set(), "obs_store": set(), "width": set(), "value": set()}
    for path in module_names().values():
        rel = str(path.relative_to(ROOT))
        for kind, what, func in _calls_and_names(path):
            if kind == "space":
                found["space"].add((rel, func))
            elif kind == "obs_store":
                found["obs_store"].add(rel)
            elif kind in ("attr", "name") and what in ("BYTES_PER_FLOAT", "box_dim", "feature_channels"):
                found["width"].add(rel)
            elif kind == "per_byte_scale":
                found["value"].add(rel)
    assert {rel for rel, _ in found["space"]} <= {layout, core, options}
    assert {func for rel, func in found["space"] if rel == core} == {"batched"}  # batching the layout's spaces
    assert {func for rel, func in found["space"] if rel == options} == {"option_action_space", "joint_action_space"}
    assert found["obs_store"] == {layout}
    assert "hydracollab_env/comm/geometry.py" in found["width"]
    assert found["width"] <= {"hydracollab_env/comm/geometry.py", "hydracollab_env/config.py"}
    assert "hydracollab_env/reward/credit.py" in found["value"]
    assert found["value"] <= {"hydracollab_env/reward/credit.py", "hydracollab_env/config.py"}


def test_the_written_once_checker_sees_a_second_copy(tmp_path):
    f = tmp_path / "copy.py"
    f.write_text(
        "def build(obs, cfg, b):\n    obs['own'][b] = 0\n    s = spaces.Box(0, 1, (3,))\n"
        "    return cfg.comm.box_dim * 4, 1.0 / cfg.reward.byte_scale\n"
    )
    kinds = {(k, w) for k, w, _ in _calls_and_names(f)}
    assert {("obs_store", "own"), ("space", "Box"), ("attr", "box_dim"), ("per_byte_scale", "/")} <= kinds
