"""The wheel has one import root: the top-level folders install under ``mmv``."""

from pathlib import Path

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
    import ast

    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_hardware_never_imports_calibration():
    for path in (ROOT / "hardware").glob("*.py"):
        for name in _imports(path):
            assert not name.startswith(("mmv.calibration", "mmv.sim.world")), (path, name)


def test_calibration_is_pure_computation():
    for path in (ROOT / "calibration").glob("*.py"):
        for name in _imports(path):
            assert not name.startswith(("serial", "click", "mmv.hardware", "mmv.formats.dataset",
                                        "mmv.formats.files", "mmv.cli")), (path, name)
        assert "print(" not in path.read_text(), path
