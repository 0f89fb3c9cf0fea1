"""The packages' import graphs have no cycle (read from the source with ``ast``, so lazy imports count too)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PROJECT_ROOT = Path(__file__).resolve().parents[2]


def import_graph(package_dir: Path) -> dict[str, set[str]]:
    """Module -> the modules of the same top-level package it imports, from every import statement.

    Every ``import``/``from ... import`` counts, also inside functions and
    ``if TYPE_CHECKING`` blocks: a lazy import hides a cycle, it does not
    remove it.  ``from a.b import c`` names the module ``a.b.c`` if there is
    one, else ``a.b``.  Importing ``a.b.c`` also runs the ``__init__`` of
    ``a.b``, so that package is an edge too, unless it is one of the
    importer's own packages (Python has begun initialising those already).
    """
    root = package_dir.parent
    modules: dict[str, Path] = {}
    for path in sorted(package_dir.rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        own_package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        imported: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
            if isinstance(node, ast.Import):
                imported.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:  # relative: from .x import y, from .. import z
                    base_parts = own_package.split(".")[
                        : len(own_package.split(".")) - node.level + 1
                    ]
                    base = ".".join(base_parts + ([node.module] if node.module else []))
                else:
                    base = node.module or ""
                for alias in node.names:
                    imported.add(
                        f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base
                    )
        edges = set()
        for target in imported:
            parts = target.split(".")
            for k in range(1, len(parts)):  # the packages whose __init__ the import runs
                package = ".".join(parts[:k])
                if package in modules and not (name + ".").startswith(package + "."):
                    edges.add(package)
            if target in modules and target != name:
                edges.add(target)
        graph[name] = edges
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as ``[a, b, ..., a]``, or None if it is acyclic (depth-first search)."""
    state: dict[str, str] = {}  # "open" while on the path, "done" after
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = "open"
        path.append(node)
        for child in sorted(graph.get(node, ())):
            if state.get(child) == "open":
                return path[path.index(child) :] + [child]
            if child not in state and (cycle := visit(child)) is not None:
                return cycle
        path.pop()
        state[node] = "done"
        return None

    for start in sorted(graph):
        if start not in state and (cycle := visit(start)) is not None:
            return cycle
    return None


@pytest.mark.parametrize("package", ["groundgazer", "labeler", "server"])
def test_package_has_no_import_cycle(package):
    graph = import_graph(PROJECT_ROOT / package)
    assert len(graph) > 5 and any(graph.values()), "the walk found no modules or no imports"
    cycle = find_cycle(graph)
    assert cycle is None, f"import cycle: {' -> '.join(cycle or [])}"


def test_the_walk_reads_the_real_import_edges():
    graph = import_graph(PROJECT_ROOT / "groundgazer")
    assert "groundgazer.floor" in graph["groundgazer.floormaker"]
    assert "groundgazer.markers" in graph["groundgazer.floor"]  # the registry validates the kinds
    assert "groundgazer.markers.base" in graph["groundgazer.markers.qr"]
    # importing groundgazer.localize.markers runs groundgazer/localize/__init__.py: that is an edge too
    assert {"groundgazer.localize", "groundgazer.localize.markers"} <= graph[
        "groundgazer.calibrate.topdown"
    ]


def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    for relative, text in files.items():
        path = tmp_path / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return tmp_path / "pkg"


@pytest.mark.parametrize(
    ("files", "cycle"),
    [
        (  # the cycle this test was written for: floor -> floormaker -> markers -> floor, one import lazy
            {
                "pkg/__init__.py": "",
                "pkg/floor.py": "def default_floor():\n    from pkg.floormaker import make_floor\n",
                "pkg/floormaker.py": "from pkg.markers import marker_modules\n",
                "pkg/markers.py": "from pkg.floor import Marker\n",
            },
            ["pkg.floor", "pkg.floormaker", "pkg.markers", "pkg.floor"],
        ),
        (  # relative imports, and a type-only import
            {
                "pkg/__init__.py": "",
                "pkg/sub/__init__.py": "",
                "pkg/sub/a.py": "from . import b\n",
                "pkg/sub/b.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ..sub.a import X\n",
            },
            ["pkg.sub.a", "pkg.sub.b", "pkg.sub.a"],
        ),
        (  # through another package's __init__
            {
                "pkg/__init__.py": "",
                "pkg/one/__init__.py": "from pkg.one.x import X\n",
                "pkg/one/x.py": "import pkg.two.y\n",
                "pkg/two/__init__.py": "",
                "pkg/two/y.py": "from pkg.one import X\n",
            },
            ["pkg.one", "pkg.one.x", "pkg.two.y", "pkg.one"],
        ),
        (  # a package __init__ re-exporting its modules, which import their siblings: no cycle
            {
                "pkg/__init__.py": "",
                "pkg/one/__init__.py": "from pkg.one.x import X\nfrom pkg.one.y import Y\n",
                "pkg/one/x.py": "from pkg.one.y import Y\nX = Y\n",
                "pkg/one/y.py": "import numpy\nY = 1\n",
            },
            None,
        ),
    ],
)
def test_a_cycle_is_found(tmp_path, files, cycle):
    assert find_cycle(import_graph(_package(tmp_path, files))) == cycle


def test_a_command_imports_only_what_it_needs() -> None:
    """``groundgazer demo`` must not pay for the other commands' imports (matplotlib for the
    floor sheets costs seconds on a loaded machine, before the demo's first frame)."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from groundgazer.cli import main\n"
        "try:\n    main(['demo', '--help'])\nexcept SystemExit:\n    pass\n"
        "print(sorted(m for m in ('matplotlib', 'groundgazer.sheets', 'groundgazer.check') "
        "if m in sys.modules))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=PROJECT_ROOT
    )
    assert "usage: groundgazer demo" in result.stdout
    assert result.stdout.strip().splitlines()[-1] == "[]"
