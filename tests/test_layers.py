"""The package's layers import only downward, and nothing imports in a cycle (imports inside
functions count: a late import is still a dependency)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "comanip"

# lowest first; a module may import from its own layer or any below it (docs/architecture.md)
LAYERS = [
    ("base", ["comanip.errors", "comanip.utils", "comanip.progress", "comanip.config",
              "comanip.loggers"]),
    ("sim", ["comanip.sim"]),
    ("artifacts", ["comanip.artifacts"]),
    ("models", ["comanip.humans", "comanip.intent", "comanip.agents"]),
    ("episodes", ["comanip.episodes"]),
    ("reporting", ["comanip.reporting"]),
    ("stages", ["comanip.stages"]),
    ("evaluation", ["comanip.evaluation"]),
    ("robot", ["comanip.robot"]),
    ("entry", ["comanip", "comanip.components", "comanip.gym", "comanip.collect", "comanip.analyze",
               "comanip.fit_intent", "comanip.fit_human", "comanip.pareto", "comanip.train",
               "comanip.evaluate", "comanip.report", "comanip.deploy"]),
]  # fmt: skip


def modules() -> dict[str, Path]:
    out = {}
    for f in PACKAGE.rglob("*.py"):
        parts = list(f.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


MODULES = modules()


def layer_of(module: str) -> int:
    best = None
    for k, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            inside = module == p or (module.startswith(p + ".") and p != "comanip")
            if inside and (best is None or len(p) > best[1]):
                best = (k, len(p))
    assert best is not None, f"{module} is in no layer: add it to LAYERS"
    return best[0]


def imports(module: str) -> set[str]:
    """Every comanip module ``module`` imports, at any depth of its code."""
    path = MODULES[module]
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package[: len(package) - node.level + 1] + ([base] if base else []))
            names = [base] + [f"{base}.{a.name}" for a in node.names]
        for name in names:
            while name and name not in MODULES:
                name = name.rpartition(".")[0]
            if name and name != module and not module.startswith(name + "."):
                found.add(name)
    return found


GRAPH = {m: imports(m) for m in MODULES}


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_go_down(module):
    mine = layer_of(module)
    up = sorted(t for t in GRAPH[module] if layer_of(t) > mine)
    assert not up, f"{module} ({LAYERS[mine][0]}) imports from higher layers: {up}"


def test_no_import_cycle():
    seen, stack, cycle = {}, [], []

    def visit(m):
        seen[m] = "open"
        stack.append(m)
        for t in sorted(GRAPH[m]):
            if seen.get(t) == "open":
                cycle.append(stack[stack.index(t):] + [t])
            elif t not in seen:
                visit(t)
        stack.pop()
        seen[m] = "done"

    for m in sorted(GRAPH):
        if m not in seen:
            visit(m)
    assert not cycle, "import cycles: " + "; ".join(" -> ".join(c) for c in cycle)


def test_the_graph_is_real():
    """The checker sees imports (a broken walker would pass everything)."""
    assert "comanip.sim.plant" in GRAPH["comanip.episodes.env"]
    assert "comanip.stages.train" in GRAPH["comanip.stages.resolve"]  # a function-level import


def test_only_reporting_draws():
    """Every figure is drawn in comanip/reporting/ (the one place that imports matplotlib)."""
    drawing = []
    for module, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) else [])  # fmt: skip
            if any(n.split(".")[0] == "matplotlib" for n in names):
                drawing.append(module)
    assert drawing and all(m.startswith("comanip.reporting") for m in drawing), drawing
