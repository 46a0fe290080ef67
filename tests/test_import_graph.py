"""The modules of ``src/rfmnet`` import each other without a cycle and in layer order, at module
or function level.

A cycle is legal Python as long as one of its imports runs late (inside a function) or reads a
name defined before the other module comes back, but it makes the import order matter and the
layers unreadable. The graph is read from the source with ``ast``; every ``import`` counts, also
inside functions (only ``if TYPE_CHECKING:`` blocks, which never run, are left out):

- ``import rfmnet.x.y`` is an edge to the module ``rfmnet.x.y``;
- ``from rfmnet.x import y`` is an edge to ``rfmnet.x.y`` if that is a module, else to
  ``rfmnet.x`` (``y`` is a name of ``rfmnet/x.py`` or one that ``rfmnet/x/__init__.py``
  re-exports: the whole ``__init__`` must have run, a real dependency).

Importing ``rfmnet.x.y`` also runs ``rfmnet/x/__init__.py`` first, but that is not an edge: a
package's ``__init__`` that re-exports its own modules would otherwise be in a cycle with each of
them, and Python imports a submodule fine while its package's ``__init__`` is still running. So
``from rfmnet.x import y`` inside the package ``rfmnet.x``, with ``y`` a module, is no cycle (as
in ``rfmnet.data.humans.generate`` and ``rfmnet.geometry.geodesics.oracle``).

Layers (:data:`LAYERS`, lowest first). A module imports only from its own layer or a lower one:

0. ``errors``, ``atomic``, ``registry``, ``runtime``, ``batching``, ``text`` -- helpers with no
   domain;
1. ``geometry`` -- one shape: I/O, operators, descriptors, geodesics (the ``.mat`` reader);
2. ``viz`` -- plots and color transfer of arrays and shapes;
3. ``data`` -- datasets on disk, shape sets, pairs, the data module, the ``dist/*.mat`` writer;
4. ``backbones``, ``fmap``, ``losses``, ``baselines`` -- the networks, functional-map blocks,
   losses and the maps that need no network;
5. ``metrics`` -- geodesic errors, PCK, scoring any predictor on test pairs, result files;
6. ``lit``, ``pretrained`` -- the Lightning module, prediction, test-time adaptation; the shipped
   checkpoint;
7. ``evaluation``, ``matching`` -- evaluating and matching with a trained model (no config);
8. ``cli`` -- the Hydra edge: configs to objects, ``train.py`` / ``eval.py`` / ``match.py``;
9. ``report`` -- ``python -m rfmnet.report``, over finished runs: an edge like ``cli``, which it
   may use for the evaluation of a run on a data config (:mod:`rfmnet.cli.builders`), never the
   entry modules ``rfmnet.cli.train`` / ``evaluate`` / ``match`` (nothing in ``src`` does).
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
ROOT = "rfmnet"

#: cycles known to exist, each as the sorted list of its modules; remove an entry when it is fixed
KNOWN_CYCLES: list[list[str]] = []  # none: add one only with a comment saying why

#: the layers, lowest first: each the top-level modules and packages of ``rfmnet`` in it
LAYERS: list[tuple[str, ...]] = [
    ("errors", "atomic", "registry", "runtime", "batching", "text"),
    ("geometry",),
    ("viz",),
    ("data",),
    ("backbones", "fmap", "losses", "baselines"),
    ("metrics",),
    ("lit", "pretrained"),
    ("evaluation", "matching"),
    ("cli",),
    ("report",),
]
#: the modules behind the root scripts: only the scripts themselves import them
ENTRY_MODULES = ("rfmnet.cli.train", "rfmnet.cli.evaluate", "rfmnet.cli.match")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted((SRC / ROOT).rglob("*.py"))}


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    """ids of the nodes under ``if TYPE_CHECKING:`` (never run, so not an import at run time)."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for stmt in node.body:
                skip.update(id(n) for n in ast.walk(stmt))
    return skip


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The ``rfmnet`` modules that module ``name`` (file ``path``) imports anywhere."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    skip = _type_checking_nodes(tree)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from .x import y / from . import y
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                out.add(sub if sub in modules else target)
    return {t for t in out if t in modules and t != name}


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle (a closed path ``a -> b -> ... -> a``) per strongly connected component."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[set[str]] = []

    def visit(v: str) -> None:  # Tarjan; the graph is small enough for recursion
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
            comp = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                components.append(comp)

    for v in sorted(graph):
        if v not in index:
            visit(v)

    cycles = []
    for comp in components:  # a shortest cycle through the component's first module
        start = min(comp)
        paths = {start: [start]}
        frontier = [start]
        found = None
        while frontier and found is None:
            nxt = []
            for v in frontier:
                for w in sorted(graph[v] & comp):
                    if w == start:
                        found = [*paths[v], start]
                        break
                    if w not in paths:
                        paths[w] = [*paths[v], w]
                        nxt.append(w)
                if found:
                    break
            frontier = nxt
        cycles.append(found)
    return cycles


def test_the_graph_is_read():
    graph = _graph()
    assert "rfmnet.fmap.sinkhorn.kernel" in graph["rfmnet.fmap.sinkhorn.autograd"]
    assert "rfmnet.fmap.sinkhorn" in graph["rfmnet.fmap.modules"]  # from ... import sinkhorn
    assert "rfmnet.fmap.modules" in graph["rfmnet.fmap"]  # a package's __init__
    assert "rfmnet.fmap.sinkhorn.softmap" in graph["rfmnet.fmap.sinkhorn"]
    # function level, and `from package import module` is an edge to the module only
    oracle = graph["rfmnet.geometry.geodesics.oracle"]
    assert "rfmnet.geometry.geodesics.heat" in oracle
    assert "rfmnet.geometry.geodesics" not in oracle


def test_cycle_finder_finds_a_function_level_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c", "a"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_in_src():
    cycles = _cycles(_graph())
    found = [sorted(set(c)) for c in cycles]
    new = [c for c in cycles if sorted(set(c)) not in KNOWN_CYCLES]
    assert not new, "import cycles in src/rfmnet:\n" + "\n".join(" -> ".join(c) for c in new)
    gone = [c for c in KNOWN_CYCLES if c not in found]
    assert not gone, f"known cycles no longer there, remove them from KNOWN_CYCLES: {gone}"


def _layer(module: str) -> int:
    """The index in :data:`LAYERS` of a module of ``rfmnet`` (``rfmnet`` itself: -1)."""
    parts = module.split(".")
    if len(parts) == 1:
        return -1
    for i, names in enumerate(LAYERS):
        if parts[1] in names:
            return i
    raise AssertionError(f"{module}: rfmnet.{parts[1]} is in no layer; add it to LAYERS")


def _upward(graph: dict[str, set[str]]) -> list[str]:
    return [
        f"{a} (layer {_layer(a)}) imports {b} (layer {_layer(b)})"
        for a in sorted(graph)
        for b in sorted(graph[a])
        if _layer(b) > _layer(a)
    ]


def test_every_module_is_in_a_layer():
    for name in _graph():
        _layer(name)
    listed = [n for names in LAYERS for n in names]
    assert len(listed) == len(set(listed)), "a name is in two layers"
    present = {n.split(".")[1] for n in _graph() if "." in n}
    assert set(listed) == present, f"LAYERS names what src/rfmnet lacks: {set(listed) - present}"


def test_layer_checker_finds_an_upward_import():
    graph = {"rfmnet.geometry.io": {"rfmnet.data.layout"}, "rfmnet.data.layout": set()}
    assert _upward(graph) == ["rfmnet.geometry.io (layer 1) imports rfmnet.data.layout (layer 3)"]
    assert _upward({"rfmnet.cli.train": {"rfmnet.lit.module", "rfmnet.errors"}}) == []


def test_imports_follow_the_layers():
    bad = _upward(_graph())
    assert not bad, "imports against the layer order (see LAYERS):\n" + "\n".join(bad)


def test_the_cli_entry_modules_are_imported_by_no_module():
    graph = _graph()
    users = sorted(a for a, bs in graph.items() for b in bs if b in ENTRY_MODULES)
    assert not users, f"modules importing {ENTRY_MODULES}: {users}"
    assert all(m in graph for m in ENTRY_MODULES)
