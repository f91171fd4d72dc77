"""The promised layout: no import circle among the project's modules, no oversized module.

The import graph is read from the source (``ast``), every ``import``/``from ... import`` of a
project module counted, the lazy ones inside functions included (a circle through a lazy import
is still a circle a reader has to untangle), those under ``if TYPE_CHECKING:`` not (they never
run). An edge goes to the module imported (``from a.b import c`` -> ``a.b.c`` when that is a
module, else ``a.b``); a package's own ``__init__`` is not an edge of its submodules (that is
how packages load).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("maner_env", "maner_agents", "baselines")
MAX_LINES = 700
#: Import circles still present, each with why it is allowed for now. The test fails when one
#: is broken (remove it here) or when any other circle appears.
KNOWN_CYCLES: dict[tuple[str, ...], str] = {}


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    is_pkg = path.name == "__init__.py"
    here = name.split(".") if is_pkg else name.split(".")[:-1]
    found: set[str] = set()

    def add(target: str) -> None:
        while target and target not in modules:
            target = target.rpartition(".")[0]
        if target and target != name:
            found.add(target)

    def typing_only(node: ast.AST) -> bool:
        test = getattr(node, "test", None)
        return isinstance(node, ast.If) and (
            (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
            or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"))

    def walk(node: ast.AST):
        for child in ast.iter_child_nodes(node):
            if not typing_only(child):
                yield child
                yield from walk(child)

    for node in walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - node.level + 1] if node.level > 1 else here
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            for alias in node.names:
                full = f"{prefix}.{alias.name}"
                add(full if full in modules else prefix)
    # A package's __init__ is not a dependency of its own submodules (it is how they load).
    return {m for m in found if not name.startswith(m + ".")}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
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


def test_the_import_graph_has_no_circle():
    modules = _modules()
    graph = {name: _imports(name, path, modules) for name, path in modules.items()}
    assert graph["maner_agents.registry"]  # the parser sees imports (the test can fail)
    assert _cycles({"a": {"b"}, "b": {"a"}}) == [["a", "b"]]
    assert {tuple(c) for c in _cycles(graph)} == set(KNOWN_CYCLES)


def test_imports_flow_one_way():
    """``baselines -> maner_agents -> maner_env`` (DESIGN.md): the env imports no agent code
    and the agents import no baseline."""
    modules = _modules()
    for name, path in modules.items():
        deps = _imports(name, path, modules)
        if name.startswith("maner_env"):
            assert not {d for d in deps if not d.startswith("maner_env")}, name
        if name.startswith("maner_agents"):
            assert not {d for d in deps if d.startswith("baselines")}, name


def test_no_module_of_the_agents_or_baselines_is_over_the_limit():
    over = {}
    for pkg in ("maner_agents", "baselines"):
        for path in (ROOT / pkg).rglob("*.py"):
            n = len(path.read_text(encoding="utf-8").splitlines())
            if n > MAX_LINES:
                over[path.relative_to(ROOT).as_posix()] = n
    assert not over, over


def test_the_paper_map_names_only_what_exists():
    """Every ``path:name`` / ``path:Class.method`` in docs/paper_map.md is defined there."""
    import re

    text = (ROOT / "docs" / "paper_map.md").read_text(encoding="utf-8")
    refs = re.findall(r"`([\w/]+\.py):([\w.]+)", text)
    assert len(refs) > 40
    for path, name in refs:
        file = ROOT / path
        assert file.is_file(), path
        tree = ast.parse(file.read_text(encoding="utf-8"))
        scope: list[ast.AST] = [tree]
        for part in name.split("."):
            found = [n for s in scope for n in ast.iter_child_nodes(s)
                     if isinstance(n, (ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef))
                     and n.name == part]
            found += [n for s in scope for n in ast.iter_child_nodes(s)
                      if isinstance(n, (ast.Assign, ast.AnnAssign)) and part in {
                          getattr(t, "id", None) for t in
                          (n.targets if isinstance(n, ast.Assign) else [n.target])}]
            assert found, f"{path}:{name} ({part!r} not found)"
            scope = found
