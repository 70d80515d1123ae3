"""The import graph of the package and its two libraries has no cycle, function-level imports included: an
import placed inside a function to dodge a loop is still a loop (the module needs the other, both ways).

An import of an enclosing package (`from .. import geometry` reaches `robustbench_sfm.geometry`; `from . import
__version__` reads the package's own `__init__`) is not an edge into that package's `__init__`: Python executes a
parent package before any module in it, so such an import never starts a module's execution."""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("robustbench_sfm", "corruptions", "attacks")


def modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for p in (ROOT / pkg).rglob("*.py"):
            name = ".".join(p.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = p
    return out


def targets(mods: dict, module: str, is_package: bool, node) -> set[str]:
    """The modules of `mods` an import statement makes `module` import."""
    if isinstance(node, ast.Import):
        wanted = [a.name for a in node.names]
    else:
        base = module if is_package else module.rpartition(".")[0]
        if node.level:
            parts = base.split(".")
            base = ".".join(parts[: len(parts) - node.level + 1])
            source = f"{base}.{node.module}" if node.module else base
        else:
            source = node.module
        # `from X import name`: the submodule X.name where there is one, else X itself
        wanted = [f"{source}.{a.name}" if f"{source}.{a.name}" in mods else source for a in node.names]
    out = set()
    for name in wanted:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        if name and name != module and not module.startswith(name + "."):  # (an enclosing package: see above)
            out.add(name)
    return out


def import_graph() -> dict[str, set[str]]:
    mods = modules()
    graph = {}
    for name, path in mods.items():
        edges = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.Import, ast.ImportFrom)) and getattr(node, "module", None) != "__future__":
                edges |= targets(mods, name, path.name == "__init__.py", node)
        graph[name] = edges
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index, low, on, stack, found, counter = {}, {}, set(), [], [], [0]
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter[0]
        counter[0] += 1
        stack.append(start)
        on.add(start)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        x = stack.pop()
                        on.discard(x)
                        comp.append(x)
                        if x == v:
                            break
                    if len(comp) > 1:
                        found.append(sorted(comp))
            elif w not in index:
                index[w] = low[w] = counter[0]
                counter[0] += 1
                stack.append(w)
                on.add(w)
                work.append((w, iter(sorted(graph[w]))))
            elif w in on:
                low[v] = min(low[v], index[w])
    return found


def test_the_import_graph_has_no_cycle():
    graph = import_graph()
    assert len(graph) > 100 and "robustbench_sfm.harness.plan" in graph["robustbench_sfm.harness.executors"]
    assert cycles(graph) == []


def test_the_cycle_finder_finds_a_loop_closed_inside_a_function():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []
