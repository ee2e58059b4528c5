"""The package forms layers (#26): no import circle anywhere in sgi_drake/, function-level
imports included (they are dependencies too), read from the source with ast; and every import
points down the layers drawn in docs/architecture.md."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "sgi_drake"

# docs/architecture.md's layers, top to bottom (a module's own submodules are in its layer; the
# package's __init__, lazy exports only, is above them all).
LAYERS = [
    ["cli"],
    ["batch"],
    ["grasp_search", "grasp_fit"],
    ["hold"],
    ["systems", "cameras"],
    ["sgi"],
    ["sensitivities"],
    ["scenario", "report"],
    ["evaluation", "collision"],
    ["gfo", "gfo_ipm", "gfo_torque"],
    ["kkt", "kkt_compiled"],
    ["models", "hands", "kinematics"],
    ["objects", "surfaces"],
    ["grasp", "grasp_io"],
    ["resources", "yaml_io", "jit", "blas", "figures"],
]


def import_graph() -> dict[str, set[str]]:
    """{module: the sgi_drake modules it imports anywhere in its source}. ``from .x import y``
    counts x, and x.y when y is a module; importing a.b also runs a's __init__."""
    modules = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    graph = {name: set() for name in modules}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom):
                base = package.split(".")[: len(package.split(".")) - node.level + 1] if node.level else []
                target = ".".join(base + ([node.module] if node.module else []))
                targets = [target] + [f"{target}.{alias.name}" for alias in node.names]
            elif isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            else:
                continue
            for target in targets:
                while target:  # a.b.c imports a.b and a too (their __init__ runs)
                    if target in modules and target != name and not name.startswith(target + "."):
                        graph[name].add(target)
                    target = target.rpartition(".")[0]
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_graph_is_read_as_python_reads_imports():
    graph = import_graph()
    assert "sgi_drake.hands.kinematics" in graph["sgi_drake.evaluation"]
    assert "sgi_drake.hands" in graph["sgi_drake.evaluation"]  # its __init__ runs first
    assert "sgi_drake.resources" in graph["sgi_drake.hands.description"]  # a function-level import
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_circle():
    assert circles(import_graph()) == []


def test_the_bottom_layer_imports_nothing_of_sgi_drake():
    graph = import_graph()
    for bottom in ("sgi_drake.yaml_io", "sgi_drake.resources", "sgi_drake.jit", "sgi_drake.blas"):
        assert graph[bottom] <= {"sgi_drake"}, (bottom, graph[bottom])


def layer(module: str) -> int:
    if module == "sgi_drake":
        return -1
    top = module.split(".")[1]
    (row,) = [i for i, names in enumerate(LAYERS) if top in names]
    return row


def test_every_import_points_down_the_layers():
    graph = import_graph()
    upward = [(a, b) for a, targets in graph.items() for b in targets if layer(b) < layer(a)]
    assert upward == []


def test_the_architecture_page_draws_these_layers():
    text = (ROOT / "docs" / "architecture.md").read_text()
    block = text.split("```text\n", 1)[1].split("```", 1)[0].splitlines()
    assert len(block) == len(LAYERS)
    for line, names in zip(block, LAYERS, strict=True):
        drawn = line.split("  ")[0].replace(",", " ").split()
        assert drawn == names, (line, names)
    modules = {name.split(".")[1] for name in import_graph() if name != "sgi_drake"}
    assert modules == {name for names in LAYERS for name in names}  # every module has its layer
