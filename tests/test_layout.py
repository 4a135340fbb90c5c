"""The package's layout: few top-level modules, no import cycles; the core loads only gtsam and numpy;
files/ and paper/ do not know each other."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

HEAVY = ("matplotlib", "yaml", "scipy", "cv2")
PACKAGE = Path(__file__).resolve().parent.parent / "gtsam_handeye"
#: The core modules allowed at the package's top level (the rest live in the stage subpackages).
MAX_TOP_LEVEL_MODULES = 8
#: TEMPORARY: files/session <-> files/stream_session, removed by the pipeline work of issue 15; delete this
#: entry when it lands (the test then asks for it).
KNOWN_CYCLES: list[set[str]] = []


def _module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(node: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """Every import statement below ``node``, at module level or in functions, but not under ``if TYPE_CHECKING:``."""
    found: list[ast.Import | ast.ImportFrom] = []
    for child in ast.iter_child_nodes(node):
        if isinstance(child, ast.If) and _is_type_checking(child.test):
            for statement in child.orelse:
                found += _imports(ast.Module(body=[statement], type_ignores=[]))
        elif isinstance(child, (ast.Import, ast.ImportFrom)):
            found.append(child)
        else:
            found += _imports(child)
    return found


def _targets(statement: ast.Import | ast.ImportFrom, package: str, modules: set[str]) -> set[str]:
    """The package's modules one import statement loads by name (relative imports resolved in ``package``)."""
    top = package.split(".", maxsplit=1)[0]
    if isinstance(statement, ast.Import):
        return {alias.name for alias in statement.names if alias.name.split(".")[0] == top}
    if statement.level:
        base = package.split(".")[: len(package.split(".")) - (statement.level - 1)]
        source = ".".join(base + ([statement.module] if statement.module else []))
    else:
        source = statement.module or ""
    if source.split(".")[0] != top:
        return set()
    # ``from pkg import name``: the submodule pkg.name if there is one, else pkg itself.
    return {f"{source}.{alias.name}" if f"{source}.{alias.name}" in modules else source for alias in statement.names}


def import_graph(root: Path) -> dict[str, set[str]]:
    """Module -> the package's modules it imports, for the package at ``root`` (a folder with __init__.py)."""
    paths = {_module_name(p, root): p for p in root.rglob("*.py")}
    graph = {}
    for name, path in paths.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets: set[str] = set()
        for statement in _imports(ast.parse(path.read_text(encoding="utf-8"))):
            targets |= _targets(statement, package, set(paths))
        graph[name] = {t for t in targets if t in paths and t != name}
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[set[str]]:
    """The strongly connected components of more than one module (Tarjan), each a set of modules."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[set[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = {stack.pop()}
            while v not in component:
                component.add(stack.pop())
            if len(component) > 1:
                cycles.append(component)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def test_few_core_modules_at_the_top_level() -> None:
    top = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert len(top) <= MAX_TOP_LEVEL_MODULES, f"{len(top)} modules at the top level: {top}; move some into a stage"


def test_no_import_cycles() -> None:
    cycles = import_cycles(import_graph(PACKAGE))
    new = [sorted(c) for c in cycles if c not in KNOWN_CYCLES]
    gone = [sorted(c) for c in KNOWN_CYCLES if c not in cycles]
    assert not new, f"import cycles: {new}"
    assert not gone, f"these cycles are gone: delete them from KNOWN_CYCLES: {gone}"


def test_the_import_graph_resolves_every_kind_of_import(tmp_path: Path) -> None:
    """Relative and absolute, module-level and in functions count; ``if TYPE_CHECKING:`` does not."""
    root = tmp_path / "pkg"
    (root / "sub").mkdir(parents=True)
    files = {
        "__init__.py": "from pkg.sub import b\n",
        "a.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg import c\nelse:\n    import os\n"
                "def f():\n    from .sub import b\n    return b\n",
        "c.py": "import pkg.a\nfrom pkg import sub\n",
        "sub/__init__.py": "",
        "sub/b.py": "from .. import c\nfrom ..sub import __name__ as n\n",
    }
    for name, text in files.items():
        (root / name).write_text(text)
    graph = import_graph(root)
    assert graph == {"pkg": {"pkg.sub.b"}, "pkg.a": {"pkg.sub.b"}, "pkg.c": {"pkg.a", "pkg.sub"},
                     "pkg.sub": set(), "pkg.sub.b": {"pkg.c", "pkg.sub"}}
    assert import_cycles(graph) == [{"pkg.a", "pkg.c", "pkg.sub.b"}]


def _loaded_after(statement: str) -> set[str]:
    code = f"import sys; {statement}; print(' '.join(sorted(sys.modules)))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    return set(done.stdout.split())


def test_core_import_loads_only_gtsam_and_numpy() -> None:
    loaded = _loaded_after("import gtsam_handeye")
    assert not {m for m in loaded if m.split(".")[0] in HEAVY}
    assert not {m for m in loaded if m.startswith(("gtsam_handeye.files", "gtsam_handeye.paper", "gtsam_handeye.cli"))}


@pytest.mark.parametrize(("package", "other"), [("files", "paper"), ("paper", "files")])
def test_subpackages_do_not_import_each_other(package: str, other: str) -> None:
    modules = {
        "files": "gtsam_handeye.files, gtsam_handeye.files.session, gtsam_handeye.files.report",
        "paper": "gtsam_handeye.paper, gtsam_handeye.paper.montecarlo, gtsam_handeye.paper.reproduction, "
                 "gtsam_handeye.paper.opencv",
    }[package]
    loaded = _loaded_after(f"import {modules}")
    assert not {m for m in loaded if m.startswith(f"gtsam_handeye.{other}")}
    assert "gtsam_handeye.cli" not in loaded


def test_version_comes_from_the_package_metadata() -> None:
    from importlib import metadata

    import gtsam_handeye

    assert gtsam_handeye.__version__ == metadata.version("gtsam-handeye")
