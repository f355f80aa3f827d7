"""The import rules of docs/architecture.md, checked on the source with ``ast`` (nothing is imported).

Every ``import`` / ``from ... import`` statement counts, at module level or inside a function. The project's modules
are ``hot_warp.*`` (``hot_warp/``), ``hot_warp.kernels.*`` (``kernels/``), ``hot_warp.hop.*`` (``hop/``) and
``bench.*`` (``bench/``); tests may import anything and are not checked. An edge goes to the module a statement
names (``from pkg import name`` to ``pkg.name`` when that is a module, else to ``pkg``); the parent packages a
Python import also runs (their ``__init__``) are not edges.
"""

import ast
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TREES = {"hot_warp": "hot_warp", "hot_warp.kernels": "kernels", "hot_warp.hop": "hop", "bench": "bench"}
"""Package name -> its folder (pyproject.toml maps kernels/ and hop/ into hot_warp)."""

BASE = {"hot_warp.constants", "hot_warp.rotations", "hot_warp.cli", "hot_warp.progress"}
"""The layer under everything: conventions, rotations, the command lines' error path and progress bars."""
KERNEL_EXCEPTIONS: set = set()
"""Imports of kernels/ beyond warp, numpy and the standard library (none: the launch wrappers take typed structures,
kernels/types.py, and the env passes the solver's arrays they need)."""
LIGHT_LAYER_HEAVY = {"torch", "rsl_rl", "pxr", "tensordict"}
"""What kernels/ and hop/ must not import at module level (the Warp layer stays light)."""


def _module_name(path: str) -> str:
    rel = os.path.relpath(path, ROOT)
    top = rel.split(os.sep)[0]
    pkg = next(p for p, d in TREES.items() if d == top)
    parts = rel[: -len(".py")].split(os.sep)[1:]
    if parts and parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join([pkg, *parts])


def _sources() -> dict[str, str]:
    """Module name -> source path of every project module."""
    out = {}
    for folder in TREES.values():
        for dirpath, dirnames, filenames in os.walk(os.path.join(ROOT, folder)):
            dirnames[:] = sorted(d for d in dirnames if not d.startswith((".", "__pycache__")) and d not in ("data", "results"))
            for f in sorted(filenames):
                if f.endswith(".py"):
                    path = os.path.join(dirpath, f)
                    out[_module_name(path)] = path
    return out


SOURCES = _sources()
TREES_PARSED = {name: ast.parse(open(path, encoding="utf-8").read(), path) for name, path in SOURCES.items()}


def _package(name: str) -> str:
    return name if SOURCES[name].endswith("__init__.py") else name.rpartition(".")[0]


def _resolve(module: str, node: ast.AST) -> list[str]:
    """The names one import statement in ``module`` imports, relative names resolved."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    base = node.module or ""
    if node.level:
        pkg = _package(module)
        for _ in range(node.level - 1):
            pkg = pkg.rpartition(".")[0]
        base = f"{pkg}.{base}" if base else pkg
    return [f"{base}.{a.name}" if f"{base}.{a.name}" in SOURCES else base for a in node.names]


def _imports() -> dict[str, list[tuple[str, int, bool]]]:
    """Module -> every (imported name, line, module level) it has, function-level imports included."""
    found = {}
    for name, tree in TREES_PARSED.items():
        top = {id(n) for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))}
        rows = []
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                rows += [(n, node.lineno, id(node) in top) for n in _resolve(name, node)]
        found[name] = rows
    return found


IMPORTS = _imports()


def _project(name: str) -> str | None:
    """The project module an imported name is (its longest known prefix), or None for a third-party one."""
    while name:
        if name in SOURCES:
            return name
        name = name.rpartition(".")[0]
    return None


def _edges() -> dict[str, set[str]]:
    graph = {m: set() for m in SOURCES}
    for m, rows in IMPORTS.items():
        for n, _, _ in rows:
            target = _project(n)
            if target and target != m:
                graph[m].add(target)
    return graph


GRAPH = _edges()


def _has_main_guard(tree: ast.Module) -> bool:
    for node in tree.body:
        if isinstance(node, ast.If) and isinstance(node.test, ast.Compare) and isinstance(node.test.left, ast.Name) \
                and node.test.left.id == "__name__":
            return True
    return False


def cli_modules() -> set[str]:
    """The package's CLI modules: a ``__main__``, or a module with a top-level ``main`` run under ``__name__ == "__main__"``."""
    out = set()
    for name, tree in TREES_PARSED.items():
        if name.startswith("bench"):
            continue  # bench/ holds scripts, run as files
        has_main = any(isinstance(n, ast.FunctionDef) and n.name == "main" for n in tree.body)
        if name.endswith(".__main__") or (has_main and _has_main_guard(tree)):
            out.add(name)
    return out


def _where(m: str, target: str) -> str:
    lines = [line for n, line, _ in IMPORTS[m] if _project(n) == target]
    return f"{os.path.relpath(SOURCES[m], ROOT)}:{lines[0]} imports {target}"


def test_the_walk_sees_the_project():
    for name in ("hot_warp.train", "hot_warp.runs", "hot_warp.policy", "hot_warp.evaluation", "hot_warp.refinement",
                 "hot_warp.rollout_export", "hot_warp.kernels.action", "hot_warp.hop.synth", "hot_warp.assets.library",
                 "bench.train_throughput"):
        assert name in SOURCES, name
    assert "hot_warp.runs" in GRAPH["hot_warp.train"] and "hot_warp.hop.synth" in GRAPH["hot_warp.runs"]
    assert {"hot_warp.train", "hot_warp.eval", "hot_warp.distill", "hot_warp.export", "hot_warp.refine",
            "hot_warp.hop.__main__", "hot_warp.assets.__main__"} <= cli_modules()


def test_no_module_imports_a_cli_module():
    """Rule 1: a CLI module parses arguments and calls library functions; nobody imports it."""
    clis = cli_modules()
    bad = [_where(m, t) for m, ts in GRAPH.items() for t in sorted(ts) if t in clis]
    assert not bad, "\n".join(bad)


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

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
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_cycle_finder_finds_cycles():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"d"}}
    assert cycles(graph) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles():
    """Rule 2: no cycles among the project's modules."""
    found = cycles(GRAPH)
    detail = [" <-> ".join(c) + ": " + "; ".join(_where(a, b) for a in c for b in sorted(GRAPH[a]) if b in c) for c in found]
    assert not found, "\n".join(detail)


def test_kernels_import_warp_numpy_and_kernels_only():
    """Rule 3: kernels/ knows nothing of the env: warp, numpy, the standard library and kernels/ (plus the solver
    imports of :data:`KERNEL_EXCEPTIONS`)."""
    bad = []
    for m, rows in IMPORTS.items():
        if not m.startswith("hot_warp.kernels"):
            continue
        for n, line, _ in rows:
            top = n.split(".")[0]
            if n.startswith("hot_warp.kernels") or top in ("warp", "numpy", "__future__") or top in sys.stdlib_module_names:
                continue
            if (m, top) not in KERNEL_EXCEPTIONS:
                bad.append(f"{os.path.relpath(SOURCES[m], ROOT)}:{line} imports {n}")
    assert not bad, "\n".join(bad)


def test_kernel_wrappers_take_no_env():
    """Rule 3: no function of kernels/ takes an ``env`` argument or reads a ``.cfg`` attribute (the launch wrappers take
    kernels/types.py's structures and the Newton state they read)."""
    bad = []
    for m, tree in TREES_PARSED.items():
        if not m.startswith("hot_warp.kernels"):
            continue
        where = os.path.relpath(SOURCES[m], ROOT)
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef) and "env" in [a.arg for a in node.args.args + node.args.kwonlyargs]:
                bad.append(f"{where}:{node.lineno} {node.name}(env, ...)")
            elif isinstance(node, ast.Attribute) and node.attr == "cfg":
                bad.append(f"{where}:{node.lineno} reads .cfg")
    assert not bad, "\n".join(bad)


def test_hop_and_assets_stay_below_the_tracker():
    """Rule 4: hop/ and hot_warp/assets/ import each other and the base layer (:data:`BASE`), never the env, the
    trainers or bench; the base layer imports only itself and the assets' error type."""
    bad = []
    for m, targets in GRAPH.items():
        if m.startswith(("hot_warp.hop", "hot_warp.assets")):
            allowed = lambda t: t.startswith(("hot_warp.hop", "hot_warp.assets")) or t in BASE  # noqa: E731
        elif m in BASE:
            allowed = lambda t: t in BASE or t == "hot_warp.assets.errors"  # noqa: E731
        else:
            continue
        bad += [_where(m, t) for t in sorted(targets) if not allowed(t)]
    assert not bad, "\n".join(bad)


def test_the_warp_layer_stays_light():
    """Rule 5: kernels/ and hop/ import no torch, rsl_rl, pxr or tensordict at module level (in a function: where needed)."""
    bad = [f"{os.path.relpath(SOURCES[m], ROOT)}:{line} imports {n} at module level"
           for m, rows in IMPORTS.items() if m.startswith(("hot_warp.kernels", "hot_warp.hop"))
           for n, line, top in rows if top and n.split(".")[0] in LIGHT_LAYER_HEAVY]
    assert not bad, "\n".join(bad)


def test_bench_is_imported_by_nobody_in_the_library():
    """Rule 6: bench/ may import the library, never the reverse."""
    bad = [_where(m, t) for m, ts in GRAPH.items() if not m.startswith("bench") for t in sorted(ts) if t.startswith("bench")]
    assert not bad, "\n".join(bad)


def test_kernels_and_hop_are_never_top_level_packages():
    """``kernels`` and ``hop`` are taken names on PyPI: they are imported as ``hot_warp.kernels`` / ``hot_warp.hop``."""
    bad = [f"{os.path.relpath(SOURCES[m], ROOT)}:{line} imports {n}" for m, rows in IMPORTS.items()
           for n, line, _ in rows if n.split(".")[0] in ("kernels", "hop")]
    assert not bad, "\n".join(bad)


RULE7_MODULES = tuple(sorted(SOURCES))
"""The modules rule 7 is checked for: every module of the project."""


@pytest.mark.parametrize("module", RULE7_MODULES)
def test_module_level_imports(module):
    """Rule 7: a function-local import only for an optional dependency, an import-time cost or the Warp layer's
    lightness (rule 5), marked ``# noqa: PLC0415`` with the reason in parentheses."""
    src = open(SOURCES[module], encoding="utf-8").read().splitlines()
    local = [line for n, line, top in IMPORTS[module] if not top]
    bad = [f"{os.path.relpath(SOURCES[module], ROOT)}:{line}: {src[line - 1].strip()}" for line in sorted(set(local))
           if "PLC0415  (" not in src[line - 1] and "PLC0415  (" not in src[line]]
    assert not bad, "\n".join(bad)
