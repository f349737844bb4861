"""Who may import whom: the dependency arrows of the packages point one way.

* ``horizon/`` (the library) imports neither ``service`` nor ``clients``. Its command dispatcher
  (``horizon/cli.py``) names the verbs' modules as strings and imports one only when its verb runs;
  it is the only place in ``horizon/`` that names them.
* ``service/`` (the product) imports no torch, no ``clients``, and from ``horizon`` only the numpy
  core: :data:`NUMPY_CORE` (geometry, imaging, model metadata, metrics, smoothing, calibration,
  edges, motion, label files),
  which itself imports nothing else from ``horizon``.
* ``clients/`` import no torch and from ``horizon`` only the numpy core; the demo
  (``clients/demo.py``, the program above everything) may also use the data builders
  (``horizon.data``: the synthetic renderer, KITTI) and start the service (``service.process``).

* No import cycles among the project's modules (``horizon``, ``service``, ``clients``,
  ``model_export``): every import statement counts, those under ``TYPE_CHECKING`` and inside
  functions too, so two modules that need each other's types share a third module instead
  (``service.connection``, ``horizon.data.synth_options``).

Each layering rule is checked twice: statically, by reading every import statement of every module (so
imports inside functions, made only when a code path runs, count too), and at run time, by
importing the modules in a fresh interpreter and looking at ``sys.modules``.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NUMPY_CORE = frozenset(
    {
        "horizon",
        "horizon.geometry",
        "horizon.imaging",
        "horizon.model_metadata",
        "horizon.metrics",
        "horizon.smoothing",
        "horizon.calibration",
        "horizon.edges",
        "horizon.motion",
        "horizon.data",
        "horizon.data.labels",
    }
)
DEMO = "clients.demo"
DISPATCHER = "horizon.cli"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def package_modules(package: str) -> dict[str, Path]:
    return {module_name(p): p for p in sorted((ROOT / package).rglob("*.py"))}


def imported_modules(path: Path, name: str) -> set[str]:
    """Every module an import statement of the file names (``from a import b`` gives ``a``, ``a.b``)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found: set[str] = set()
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolve against the file's package
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return found


def top(name: str) -> str:
    return name.split(".")[0]


def horizon_modules_in(imports: set[str], known: set[str]) -> set[str]:
    """The ``horizon`` modules among ``imports`` (``from horizon.x import Name`` counts as ``x``)."""
    return {m for m in imports if top(m) == "horizon" and m in known}


HORIZON = package_modules("horizon")
SERVICE = package_modules("service")
CLIENTS = package_modules("clients")


def test_the_core_exists() -> None:
    assert set(NUMPY_CORE) <= set(HORIZON), sorted(set(NUMPY_CORE) - set(HORIZON))


@pytest.mark.parametrize("name", sorted(HORIZON))
def test_horizon_imports_neither_service_nor_clients(name: str) -> None:
    imports = imported_modules(HORIZON[name], name)
    assert not {m for m in imports if top(m) in ("service", "clients")}, name
    if name == DISPATCHER:
        return
    # Not by name either (importlib.import_module("clients.x")): only the dispatcher may do that.
    tree = ast.parse(HORIZON[name].read_text())
    named = {
        node.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant)
        and isinstance(node.value, str)
        and node.value.startswith(("service.", "clients."))
    }
    assert not named, f"{name} names {sorted(named)}"


@pytest.mark.parametrize("name", sorted(NUMPY_CORE))
def test_the_core_imports_only_the_core(name: str) -> None:
    imports = imported_modules(HORIZON[name], name)
    assert not {m for m in imports if top(m) == "torch"}
    assert horizon_modules_in(imports, set(HORIZON)) <= NUMPY_CORE, name


@pytest.mark.parametrize("name", sorted(SERVICE))
def test_service_imports_only_the_core(name: str) -> None:
    imports = imported_modules(SERVICE[name], name)
    assert not {m for m in imports if top(m) in ("torch", "clients")}, name
    outside = horizon_modules_in(imports, set(HORIZON)) - NUMPY_CORE
    assert not outside, f"{name} imports {sorted(outside)}"


@pytest.mark.parametrize("name", sorted(CLIENTS))
def test_clients_import_only_the_core(name: str) -> None:
    imports = imported_modules(CLIENTS[name], name)
    assert not {m for m in imports if top(m) == "torch"}, name
    used = horizon_modules_in(imports, set(HORIZON))
    services = {m for m in imports if top(m) == "service" and m in SERVICE}
    if name == DEMO:
        used = {m for m in used if not m.startswith("horizon.data.")}
        services -= {"service", "service.process"}
    assert used <= NUMPY_CORE, f"{name} imports {sorted(used - NUMPY_CORE)}"
    assert not services, f"{name} imports {sorted(services)}"


def loaded_after_importing(modules: list[str]) -> list[str]:
    """The ``sys.modules`` of a fresh interpreter after importing ``modules``."""
    code = (
        "import importlib, json, sys\n"
        f"for name in {modules!r}:\n"
        "    importlib.import_module(name)\n"
        "print(json.dumps(sorted(sys.modules)))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    loaded: list[str] = json.loads(done.stdout.strip().splitlines()[-1])
    return loaded


def test_importing_the_service_loads_only_the_core() -> None:
    loaded = loaded_after_importing(sorted(SERVICE))
    assert not [m for m in loaded if top(m) in ("torch", "clients")]
    assert {m for m in loaded if top(m) == "horizon"} <= NUMPY_CORE


def test_importing_the_clients_loads_no_torch() -> None:
    loaded = loaded_after_importing(sorted(CLIENTS))
    assert not [m for m in loaded if top(m) == "torch"]
    library = {m for m in loaded if top(m) == "horizon"}
    assert {m for m in library if not m.startswith("horizon.data.")} <= NUMPY_CORE


def test_importing_the_library_loads_neither_service_nor_clients() -> None:
    loaded = loaded_after_importing(sorted(HORIZON))
    assert not [m for m in loaded if top(m) in ("service", "clients")]


def test_the_scan_sees_lazy_and_relative_imports(tmp_path: Path) -> None:
    source = tmp_path / "mod.py"
    source.write_text(
        "import numpy as np\n"
        "def later():\n"
        "    import torch.nn\n"
        "    from clients.stream import run\n"
        "    from ..imaging import apply_fit\n"
        "    from . import labels\n"
    )
    found = imported_modules(source, "horizon.data.mod")
    assert {"numpy", "torch.nn", "clients.stream", "clients.stream.run"} <= found
    assert {"horizon.imaging", "horizon.imaging.apply_fit", "horizon.data.labels"} <= found


# -- no import cycles ---------------------------------------------------------------------------------
PROJECT = {
    **HORIZON,
    **SERVICE,
    **CLIENTS,
    **package_modules("model_export"),
}


def import_edges(path: Path, name: str, known: set[str]) -> set[str]:
    """The project modules a file imports: ``from a import b`` gives ``a.b`` when that is a module,
    else ``a``; ``import a.b.c`` gives its longest known prefix. Every statement counts, wherever
    it stands (``TYPE_CHECKING`` blocks, functions)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                target = alias.name
                while target and target not in known:
                    target = target.rpartition(".")[0]
                if target:
                    found.add(target)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            for alias in node.names:
                if f"{base}.{alias.name}" in known:
                    found.add(f"{base}.{alias.name}")
                elif base in known:
                    found.add(base)
    found.discard(name)
    return found


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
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
    return cycles


def test_no_import_cycles() -> None:
    known = set(PROJECT)
    graph = {name: import_edges(path, name, known) for name, path in PROJECT.items()}
    cycles = import_cycles(graph)
    assert not cycles, "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_the_cycle_check_sees_type_checking_and_lazy_imports(tmp_path: Path) -> None:
    (tmp_path / "a.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.b import Thing\n"
    )
    (tmp_path / "b.py").write_text("def later():\n    import pkg.c\n")
    (tmp_path / "c.py").write_text("from pkg import a\n")
    (tmp_path / "d.py").write_text("import pkg.a\n")
    known = {"pkg.a", "pkg.b", "pkg.c", "pkg.d"}
    graph = {m: import_edges(tmp_path / f"{m[4:]}.py", m, known) for m in known}
    assert graph["pkg.a"] == {"pkg.b"} and graph["pkg.b"] == {"pkg.c"}
    assert import_cycles(graph) == [["pkg.a", "pkg.b", "pkg.c"]]
