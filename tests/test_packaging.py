"""The wheel has one import root: the top-level folders install under ``mmv``."""

import ast
from pathlib import Path

import pytest

import mmv
import mmv.calibration
import mmv.eval
import mmv.hardware

ROOT = Path(__file__).resolve().parents[1]


def test_folders_install_under_the_mmv_root():
    assert Path(mmv.__file__).parent == ROOT / "mmv"
    assert Path(mmv.calibration.__file__).parent == ROOT / "calibration"
    assert Path(mmv.hardware.__file__).parent == ROOT / "hardware"
    assert Path(mmv.eval.__file__).parent == ROOT / "eval"


def test_eval_does_not_hide_the_builtin():
    assert callable(eval) and eval("1 + 1") == 2


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_hardware_never_imports_calibration():
    for path in (ROOT / "hardware").rglob("*.py"):
        for name in _imports(path):
            assert not name.startswith(("mmv.calibration", "mmv.sim", "mmv.formats")), \
                (path, name)


def test_calibration_is_pure_computation():
    # No files, ports, printing or command line: nothing of mmv/ but its errors.
    for path in (ROOT / "calibration").rglob("*.py"):
        for name in _imports(path):
            assert not name.startswith(("serial", "click", "mmv.hardware", "mmv.eval")), \
                (path, name)
            assert not name.startswith("mmv.") or name.startswith("mmv.calibration") or \
                name == "mmv.errors", (path, name)
        assert "print(" not in path.read_text(), path


# --- the modules' graph: every import, at the top, in a function or for type checkers ---

PACKAGES = {"mmv": "mmv", "calibration": "mmv.calibration", "hardware": "mmv.hardware",
            "eval": "mmv.eval"}


def _modules() -> dict[str, Path]:
    """Every module of the project by its installed name."""
    out = {}
    for folder, package in PACKAGES.items():
        for path in (ROOT / folder).rglob("*.py"):
            parts = [p for p in path.relative_to(ROOT / folder).with_suffix("").parts
                     if p != "__init__"]
            out[".".join([package, *parts])] = path
    return out


MODULES = _modules()


def _edges(name: str, path: Path) -> set[str]:
    """The project modules ``name`` imports (a package's ``__init__`` counts as its own
    module: ``from mmv.sim import world`` imports ``mmv.sim.world``)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name in MODULES)
        elif isinstance(node, ast.ImportFrom) and node.module:
            for a in node.names:
                full = f"{node.module}.{a.name}"
                out.add(full if full in MODULES else node.module)
    return {m for m in out if m in MODULES and m != name}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def visit(v: str) -> None:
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
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_two_modules_import_each_other_even_lazily():
    # Lazy and TYPE_CHECKING imports count: a circle held together by them is still one.
    # The curated __init__ of mmv and mmv.calibration re-export, for users, what modules
    # below them define: their edges point down only, and are left out.
    graph = {name: _edges(name, path) for name, path in MODULES.items()}
    for package in ("mmv", "mmv.calibration"):
        graph[package] = set()
    assert _cycles(graph) == []


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def _defined(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Name,)) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
    return names


@pytest.mark.parametrize("folder", [*PACKAGES, "tests"])
def test_no_private_name_leaves_its_module_and_each_name_has_one_home(folder):
    defined = {name: _defined(path) for name, path in MODULES.items()}
    for path in (ROOT / folder).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.ImportFrom) or node.module not in MODULES:
                continue
            for a in node.names:
                where = f"{path.relative_to(ROOT)}:{node.lineno}"
                # Tests may reach a module's private helpers (white-box tests, faults
                # injected where a write happens); the project's modules may not.
                assert folder == "tests" or not a.name.startswith("_"), \
                    f"{where}: {node.module}.{a.name} is private"
                if MODULES[node.module].name != "__init__.py" and \
                        f"{node.module}.{a.name}" not in MODULES:
                    assert a.name in defined[node.module], \
                        f"{where}: {a.name} is not {node.module}'s own: import it from its home"


@pytest.mark.parametrize("folder", PACKAGES)
def test_no_module_reaches_into_another_modules_private_names(folder):
    for path in (ROOT / folder).rglob("*.py"):
        tree = ast.parse(path.read_text())
        aliases = set()  # local names of imported project modules
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                aliases.update(a.asname for a in node.names if a.name in MODULES and a.asname)
            elif isinstance(node, ast.ImportFrom) and node.module:
                aliases.update(a.asname or a.name for a in node.names
                               if f"{node.module}.{a.name}" in MODULES)
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and \
                    node.value.id in aliases and node.attr.startswith("_") and \
                    not node.attr.startswith("__"):
                raise AssertionError(f"{path.relative_to(ROOT)}:{node.lineno}: "
                                     f"{node.value.id}.{node.attr} is private")

