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


def string_import(node) -> ast.Import | None:
    """`importlib.import_module("a.b")` (or `import_module(...)`) with a literal absolute name, as the
    `import a.b` statement it amounts to: a module loaded by a string is still an edge."""
    if not isinstance(node, ast.Call) or not node.args or not isinstance(node.args[0], ast.Constant):
        return None
    func = node.func
    called = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else None
    name = node.args[0].value
    if called != "import_module" or not isinstance(name, str) or name.startswith("."):
        return None
    return ast.Import(names=[ast.alias(name=name)])


def import_graph(sources: dict[str, str] | None = None) -> dict[str, set[str]]:
    """module -> the modules it imports; ``sources`` (module -> its code) instead of the packages' files."""
    mods = modules() if sources is None else dict.fromkeys(sources)
    graph = {}
    for name, path in mods.items():
        edges = set()
        code = path.read_text() if sources is None else sources[name]
        is_package = sources is None and path.name == "__init__.py"
        for node in ast.walk(ast.parse(code)):
            node = string_import(node) or node
            if isinstance(node, (ast.Import, ast.ImportFrom)) and getattr(node, "module", None) != "__future__":
                edges |= targets(mods, name, is_package, node)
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


def test_a_module_imported_by_a_string_is_an_edge():
    graph = import_graph({"pkg.registry": "import importlib\ndef f():\n    importlib.import_module('pkg.zoo')\n",
                          "pkg.zoo": "from importlib import import_module\nimport_module('pkg.registry')\n"})
    assert graph == {"pkg.registry": {"pkg.zoo"}, "pkg.zoo": {"pkg.registry"}}
    assert cycles(graph) == [["pkg.registry", "pkg.zoo"]]
    # the real one: the registry loads the zoo's table by its name, and the zoo never imports the registry
    real = import_graph()
    assert "robustbench_sfm.models.zoo" in real["robustbench_sfm.registry"]
    assert "robustbench_sfm.registry" not in real["robustbench_sfm.models.zoo"]


def test_the_cycle_finder_finds_a_loop_closed_inside_a_function():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []
