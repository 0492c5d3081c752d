"""The import graph of ``ltrrie/`` and ``annotation_site/``, read with ``ast`` (nothing is imported): no cycles
between modules, the core imports nothing above it, the annotation site only the core and the vocabulary.

Every ``import`` statement counts, at module level or inside a function. ``from P import N`` is an arrow to the
module ``P.N`` when that is a module of the project, else to ``P`` (so importing a name a package ``__init__``
re-exports is an arrow to that ``__init__``, whose own imports are arrows too). Importing ``a.b.c`` is an arrow to
``a.b.c`` only, not to the parent packages Python runs on the way (that would make every package with a
re-exporting ``__init__`` a cycle with its own submodules).
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("ltrrie", "annotation_site")


def project_modules() -> dict[str, Path]:
    """Module name -> file, for every .py file of the packages (a package is its ``__init__``)."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _resolve(module: str, is_package: bool, level: int, target: str | None) -> str:
    """The absolute name of a (possibly relative) ``from`` import's module."""
    if not level:
        return target or ""
    base = module.split(".")
    base = base if is_package else base[:-1]
    base = base[:len(base) - (level - 1)]
    return ".".join(base + ([target] if target else []))


def imports_of(module: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules ``module`` imports anywhere in its file."""
    tree = ast.parse(path.read_text(), str(path))
    is_package = path.name == "__init__.py"
    out: set[str] = set()

    def add(name: str) -> None:
        # the longest project module that ``name`` starts with (``ltrrie.x.y.attr`` -> ``ltrrie.x.y``)
        parts = name.split(".")
        for n in range(len(parts), 0, -1):
            cand = ".".join(parts[:n])
            if cand in modules:
                out.add(cand)
                return

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(module, is_package, node.level, node.module)
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                add(sub if sub in modules else base)
    out.discard(module)
    return out


def import_graph() -> dict[str, set[str]]:
    modules = project_modules()
    return {m: imports_of(m, p, modules) for m, p in modules.items()}


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's algorithm (iterative): the strongly connected components, each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    comps: list[list[str]] = []
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, it = work[-1]
            for nxt in it:
                if nxt not in index:
                    index[nxt] = low[nxt] = counter
                    counter += 1
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(sorted(graph.get(nxt, ())))))
                    break
                if nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == node:
                            break
                    comps.append(sorted(comp))
    return comps


def _inside(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def describe_cycle(comp: list[str], graph: dict[str, set[str]]) -> str:
    """The component and its arrows, e.g. ``a -> b, b -> a``."""
    members = set(comp)
    arrows = [f"{a} -> {b}" for a in comp for b in sorted(graph[a]) if b in members]
    return "{" + ", ".join(comp) + "}: " + ", ".join(arrows)


# --- the checker checked on small graphs first (so the real checks below can fail) ---

def test_scc_finds_cycles_and_leaves_chains():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set(), "f": {"g"}, "g": {"f"}}
    comps = [c for c in strongly_connected(graph) if len(c) > 1]
    assert sorted(comps) == [["a", "b", "c"], ["f", "g"]]
    assert [c for c in strongly_connected({"a": {"b"}, "b": set()}) if len(c) > 1] == []


def test_import_reader_counts_function_level_and_reexports(tmp_path):
    pkg = tmp_path / "p"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("from p.sub.x import f\n")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "x.py").write_text("def f():\n    from p import g\n    from . import y\n")
    (pkg / "sub" / "y.py").write_text("import p.sub.x as xx\nfrom p.sub import x\nfrom ..sub.x import f\n")
    modules = {"p": pkg / "__init__.py", "p.sub": pkg / "sub" / "__init__.py", "p.sub.x": pkg / "sub" / "x.py",
               "p.sub.y": pkg / "sub" / "y.py"}
    graph = {m: imports_of(m, path, modules) for m, path in modules.items()}
    assert graph == {"p": {"p.sub.x"}, "p.sub": set(), "p.sub.x": {"p", "p.sub.y"}, "p.sub.y": {"p.sub.x"}}
    assert [c for c in strongly_connected(graph) if len(c) > 1] == [["p", "p.sub.x", "p.sub.y"]]


# --- the project's graph ---

def test_no_import_cycles():
    graph = import_graph()
    cycles = [describe_cycle(c, graph) for c in strongly_connected(graph) if len(c) > 1]
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


def test_core_imports_only_core():
    graph = import_graph()
    bad = [f"{m} -> {d}" for m in sorted(graph) if _inside(m, "ltrrie.core")
           for d in sorted(graph[m]) if not _inside(d, "ltrrie.core")]
    assert not bad, "ltrrie.core imports modules above it:\n" + "\n".join(bad)


def test_annotation_site_imports_only_core_and_vocab():
    graph = import_graph()
    bad = [f"{m} -> {d}" for m in sorted(graph) if _inside(m, "annotation_site")
           for d in sorted(graph[m]) if _inside(d, "ltrrie")
           and not (_inside(d, "ltrrie.core") or _inside(d, "ltrrie.vocab"))]
    assert not bad, "annotation_site imports ltrrie outside ltrrie.core / ltrrie.vocab:\n" + "\n".join(bad)
