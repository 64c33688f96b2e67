"""No import cycles in the rig's packages, hidden or not: every import counts, those made inside
a function (to load a module late) and under ``TYPE_CHECKING`` too, since a cycle held apart
only by where an import sits breaks the day someone moves it. What two modules share belongs in
a third below both."""

from __future__ import annotations

import ast
from pathlib import Path

from tests.conftest import REPO

PACKAGES = ("hil", "plant", "controllers")


def modules(root: Path, packages=PACKAGES) -> dict[str, Path]:
    out = {}
    for pkg in packages:
        for path in (root / pkg).rglob("*.py"):
            name = ".".join(path.relative_to(root).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = path
    return out


def import_graph(root: Path, packages=PACKAGES) -> dict[str, set[str]]:
    """Module -> the modules of ``packages`` it imports, anywhere in its file."""
    mods = modules(root, packages)

    def known(name: str) -> str | None:  # the module a dotted name lands in (a package's name is its __init__)
        parts = name.split(".")
        return next((".".join(parts[:i]) for i in range(len(parts), 0, -1) if ".".join(parts[:i]) in mods), None)

    graph = {m: set() for m in mods}
    for mod, path in mods.items():
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [known(a.name) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*up, *([node.module] if node.module else [])])
                targets = [known(f"{base}.{a.name}") or known(base) for a in node.names]
            else:
                continue
            graph[mod].update(t for t in targets if t and t != mod)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Each cycle once, as the path that closes it (``a -> b -> a``), found by a depth-first walk."""
    found, seen, done = [], set(), set()

    def walk(node: str, path: list[str]) -> None:
        seen.add(node)
        path.append(node)
        for nxt in sorted(graph[node]):
            if nxt in path:
                cycle = path[path.index(nxt):] + [nxt]
                if frozenset(cycle) not in done:
                    done.add(frozenset(cycle))
                    found.append(cycle)
            elif nxt not in seen:
                walk(nxt, path)
        path.pop()

    for node in sorted(graph):
        if node not in seen:
            walk(node, [])
    return found


def test_the_packages_import_each_other_without_a_cycle():
    graph = import_graph(REPO)
    assert len(graph) > 100, f"only {len(graph)} modules found under {REPO}"
    found = cycles(graph)
    assert not found, "import cycles (function-level imports included):\n" + "\n".join(" -> ".join(c) for c in found)


def test_a_cycle_behind_a_late_import_is_found(tmp_path):
    (tmp_path / "hil").mkdir()
    (tmp_path / "hil" / "__init__.py").write_text("")
    (tmp_path / "hil" / "a.py").write_text("from hil.b import B\nA = 1\n")
    (tmp_path / "hil" / "b.py").write_text("def late():\n    from hil import a\n    return a.A\nB = 2\n")
    (tmp_path / "hil" / "c.py").write_text("from . import b\n")
    assert cycles(import_graph(tmp_path, ("hil",))) == [["hil.a", "hil.b", "hil.a"]]
