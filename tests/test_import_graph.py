"""The project's import graph: no cycle between modules, and data flowing one way between packages.

Every ``import`` statement counts, at module level or inside a function (a lazy import is still a dependency),
type-only imports included. The rules:

* no module takes part in an import cycle;
* ``hybrid_transport`` (the core) never imports ``learning``, and ``controllers`` never imports ``learning``
  (a trained policy reaches the controller registry by name, not by import);
* the core's lower layers (configuration, simulation, task, deployment path, kinematics, evaluation) never import
  ``controllers``: only the layers that run controllers (the CLI, the probes, the benchmarks) do.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hybrid_transport", "controllers", "learning")
#: subpackages and modules of hybrid_transport that sit below the controllers
CORE_BELOW_CONTROLLERS = ("config", "sim", "task", "deploy", "kinematics", "evaluation", "paths", "output_dir",
                          "machine_limits")


def module_files(root: Path, packages: Iterable[str]) -> dict[str, Path]:
    """``{dotted module name: file}`` of every Python file under ``root/<package>``."""
    found = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The longest prefix of ``name`` that is one of ``modules`` (``a.b.f`` -> ``a.b`` for a function f)."""
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """``{module: modules it imports}``, restricted to ``modules``, relative imports resolved."""
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                candidates = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    origin = ".".join(base + ([node.module] if node.module else []))
                else:
                    origin = node.module or ""
                candidates = [f"{origin}.{alias.name}" for alias in node.names]
            else:
                continue
            targets.update(t for t in (_resolve(c, modules) for c in candidates) if t is not None and t != name)
        graph[name] = targets
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        cycles.append(sorted(component))
            elif child not in index:
                index[child] = low[child] = len(index)
                stack.append(child)
                on_stack.add(child)
                work.append((child, iter(sorted(graph[child]))))
            elif child in on_stack:
                low[node] = min(low[node], index[child])
    return cycles


def forbidden_imports(graph: dict[str, set[str]], importer: str, imported: str) -> list[str]:
    """``"a -> b"`` for every import of a module under ``imported`` by a module under ``importer``."""

    def under(module: str, prefix: str) -> bool:
        return module == prefix or module.startswith(prefix + ".")

    return sorted(f"{a} -> {b}" for a, targets in graph.items() if under(a, importer)
                  for b in targets if under(b, imported))


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    return import_graph(module_files(ROOT, PACKAGES))


def test_the_walker_finds_a_cycle_through_a_lazy_relative_import(tmp_path):
    package = tmp_path / "pkg"
    (package / "sub").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("from pkg.sub import b\n")
    (package / "sub" / "__init__.py").write_text("")
    (package / "sub" / "b.py").write_text("def f():\n    from ..c import g\n")
    (package / "c.py").write_text("import pkg.a\n\ndef g():\n    pass\n")
    (package / "d.py").write_text("from pkg.c import g\n")
    found = import_graph(module_files(tmp_path, ["pkg"]))
    assert found["pkg.sub.b"] == {"pkg.c"}
    assert import_cycles(found) == [["pkg.a", "pkg.c", "pkg.sub.b"]]
    assert forbidden_imports(found, "pkg.sub", "pkg") == ["pkg.sub.b -> pkg.c"]


def test_the_project_has_no_import_cycle(graph):
    assert len(graph) > 100  # every package was walked
    assert import_cycles(graph) == []


def test_the_core_and_the_controllers_never_import_learning(graph):
    assert forbidden_imports(graph, "hybrid_transport", "learning") == []
    assert forbidden_imports(graph, "controllers", "learning") == []


@pytest.mark.parametrize("layer", CORE_BELOW_CONTROLLERS)
def test_the_core_below_the_controllers_never_imports_them(graph, layer):
    assert f"hybrid_transport.{layer}" in graph
    assert forbidden_imports(graph, f"hybrid_transport.{layer}", "controllers") == []
