"""The import graph (read with ``ast``, function-level imports included): libraries never import apps, imports run
one way between the packages, and no import circle spans files."""
from __future__ import annotations

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: a package may import only packages of a lower layer (and itself): losses read the model modules' TensorDict keys
LAYERS = {"cellworld": 0, "modules": 1, "losses": 2, "replay": 2, "analysis": 3, "training": 4, "llm_agent": 5, "study": 5}


def _modules() -> dict[str, pathlib.Path]:
    out = {}
    for pkg in LAYERS:
        for p in (ROOT / pkg).rglob("*.py"):
            parts = list(p.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = p
    return out


def _imports(name: str, path: pathlib.Path, modules: dict) -> set[str]:
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(parts + ([node.module] if node.module else []))
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        found |= {t for t in targets if t in modules or t.split(".")[0] in LAYERS}
    return found - {name}


def test_imports_run_down_the_layers():
    modules = _modules()
    bad = []
    for name, path in modules.items():
        src = name.split(".")[0]
        for target in _imports(name, path, modules):
            dst = target.split(".")[0]
            if dst != src and LAYERS[dst] >= LAYERS[src]:
                bad.append(f"{path.relative_to(ROOT)} imports {target}")
    assert not bad, "imports that run up or sideways:\n" + "\n".join(sorted(bad))


def _graph(modules: dict) -> dict[str, set[str]]:
    """module → the modules it imports, edges into a package's ``__init__.py`` included (``from .kernel import X``
    runs ``cellworld/kernel/__init__.py``, which imports its submodules). A package's own ``__init__`` importing its
    submodules is the package's make-up, not a circle, so a submodule's edge up into its own package's
    ``__init__`` is left out (Python has already started that ``__init__`` when the submodule runs)."""
    graph = {}
    for n, p in modules.items():
        edges = set()
        for t in _imports(n, p, modules):
            if t not in modules:
                continue
            if modules[t].name == "__init__.py" and (n + ".").startswith(t + "."):
                continue                                    # a submodule reaching its own package
            edges.add(t)
        graph[n] = edges
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    index, low, stack, on, cycles, counter = {}, {}, [], set(), [], [0]

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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
                cycles.append(sorted(comp))
    for v in graph:
        if v not in index:
            visit(v)
    return cycles


def test_no_import_circle_across_files():
    cycles = _cycles(_graph(_modules()))
    assert not cycles, f"import circles: {cycles}"


def test_the_graph_sees_edges_into_packages_and_the_kernel_circle():
    """The checker itself: an import of a package (``from .kernel import CKernel``) is an edge into its
    ``__init__``, and the engine ↔ kernel backend circle (the backend importing the engine back) is found."""
    modules = _modules()
    graph = _graph(modules)
    assert "cellworld.kernel" in graph["cellworld.engine"]
    assert "cellworld.kernel.backend" in graph["cellworld.kernel"]
    graph["cellworld.kernel.backend"] = graph["cellworld.kernel.backend"] | {"cellworld.engine"}
    assert any({"cellworld.engine", "cellworld.kernel", "cellworld.kernel.backend"} <= set(c)
               for c in _cycles(graph))
