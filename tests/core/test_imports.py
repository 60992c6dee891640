"""No import cycles among the package's modules, function-level imports included (a
package's __init__ re-exporting its submodules aside)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2] / "harness" / "prigo_harness"


def import_graph() -> dict:
    mods = {}
    for f in ROOT.rglob("*.py"):
        name = "prigo_harness." + ".".join(f.relative_to(ROOT).with_suffix("").parts)
        mods[name.removesuffix(".__init__")] = f
    packages = {m for m, f in mods.items() if f.name == "__init__.py"}
    graph = {}
    for m, f in mods.items():
        if m in packages:
            continue
        pkg = m.rsplit(".", 1)[0]
        out = set()
        for node in ast.walk(ast.parse(f.read_text())):  # every import, at any depth
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    parts = pkg.split(".")
                    target = ".".join(parts[: len(parts) - node.level + 1]) + ("." + node.module if node.module else "")
                else:
                    target = node.module or ""
                names = [target, *(f"{target}.{a.name}" for a in node.names)]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            out |= {n for n in names if n in mods and n not in packages and n != m}
        graph[m] = out
    return graph


def cycles(graph: dict) -> list:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, found, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_the_package_has_no_import_cycle():
    graph = import_graph()
    assert len(graph) > 100
    assert cycles(graph) == []
