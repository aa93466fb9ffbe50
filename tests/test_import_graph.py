"""The project's module import graph, read from the source with ast: every import between modules
of stt_rl/ and envs/, at module level and inside functions alike, so a cycle cannot hide behind a
function-level import. No cycles; the SAC package imports nothing from envs."""
from __future__ import annotations

import ast
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ("stt_rl", "envs")


def _modules() -> dict[str, str]:
    """{dotted module name: file} of every module of the packages (a package is its __init__)."""
    out = {}
    for pkg in PACKAGES:
        for d, _, files in os.walk(os.path.join(ROOT, pkg)):
            for f in files:
                if not f.endswith(".py"):
                    continue
                rel = os.path.relpath(os.path.join(d, f), ROOT)[:-3].split(os.sep)
                if rel[-1] == "__init__":
                    rel = rel[:-1]
                out[".".join(rel)] = os.path.join(d, f)
    return out


def _imports(name: str, path: str, modules) -> set[str]:
    """The project modules that module `name` (file `path`) imports, anywhere in it."""
    is_pkg = path.endswith("__init__.py")
    tree = ast.parse(open(path, encoding="utf-8").read(), path)
    out = set()

    def add(target: str):
        while target and target not in modules:  # `import a.b.c` of a non-module: its package
            target = target.rpartition(".")[0]
        if target and target != name:
            out.add(target)

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                add(a.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for a in node.names:
                sub = f"{mod}.{a.name}"
                add(sub if sub in modules else mod)
    return out


def _graph():
    modules = _modules()
    return {m: _imports(m, p, modules) for m, p in modules.items()}


def _cycles(graph) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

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
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_graph_sees_function_level_and_relative_imports():
    g = _graph()
    assert {"stt_rl.task", "stt_rl.train", "envs.aids", "stt_rl.sac.trainer"} <= set(g)
    assert "stt_rl.sac.update" in g["stt_rl.sac.trainer"]  # from .update import ...
    assert "stt_rl.task" in g["stt_rl.train"] and "stt_rl.task" in g["stt_rl.evaluate"]
    cyc = _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}})
    assert cyc == [["a", "b", "c"]]


def test_no_import_cycles():
    cycles = _cycles(_graph())
    assert not cycles, "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_sac_imports_nothing_from_envs():
    g = _graph()
    bad = {m: sorted(t for t in ts if t.split(".")[0] == "envs")
           for m, ts in g.items() if m.startswith("stt_rl.sac")}
    assert not any(bad.values()), bad


def test_nothing_imports_the_train_cli():
    """train is a CLI over stt_rl.task: the library builds runs through task, never through it."""
    g = _graph()
    assert not [m for m, ts in g.items() if "stt_rl.train" in ts]
