"""The public Python API: mmv's and mmv.calibration's re-exports, and docs/python.md's example."""

import doctest
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

import mmv
import mmv.calibration

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = [mmv, mmv.calibration]


def test_the_python_page_runs_as_a_doctest():
    result = doctest.testfile(str(ROOT / "docs" / "python.md"), module_relative=False,
                              optionflags=doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.attempted > 0
    assert result.failed == 0, result


@pytest.mark.parametrize("package", PACKAGES, ids=lambda p: p.__name__)
def test_every_public_name_is_the_object_of_its_home_module(package):
    assert package.__all__, package.__name__
    assert len(set(package.__all__)) == len(package.__all__)
    assert set(package.__all__) == set(package._EXPORTS)
    for name in package.__all__:
        home = importlib.import_module(f"{package.__name__}.{package._EXPORTS[name]}")
        assert getattr(package, name) is getattr(home, name), name
        # Where a name is defined, it is the home module's own (not one it imported).
        module = getattr(getattr(home, name), "__module__", home.__name__)
        assert module in (home.__name__, "builtins"), (name, module)


def test_named_examples_of_the_api():
    import mmv.formats.dataset
    import mmv.sim.world
    from mmv.calibration import geometry, methods, refine, results

    assert mmv.Session is importlib.import_module("mmv.session").Session
    assert mmv.load_dataset is mmv.formats.dataset.load_dataset
    assert mmv.SimConfig is mmv.sim.world.SimConfig
    assert mmv.calibration.METHOD_NAMES is methods.METHOD_NAMES
    assert mmv.calibration.refine_hand_eye is refine.refine_hand_eye
    assert mmv.calibration.HandEyeResult is results.HandEyeResult
    assert mmv.calibration.invert is geometry.invert
    from mmv import InputError, Session  # noqa: F401  (a from-import resolves lazily too)
    from mmv.calibration import CameraModel, triangulate  # noqa: F401
    assert mmv.calibration is sys.modules["mmv.calibration"]
    assert mmv.__version__


@pytest.mark.parametrize("package", PACKAGES, ids=lambda p: p.__name__)
def test_dir_lists_the_public_names(package):
    names = dir(package)
    assert set(package.__all__) <= set(names)
    assert "__getattr__" in names and names == sorted(names)


@pytest.mark.parametrize("package", PACKAGES, ids=lambda p: p.__name__)
def test_an_unknown_name_is_an_attribute_error(package):
    with pytest.raises(AttributeError, match=f"module '{package.__name__}' has no attribute "
                                             "'no_such_name'"):
        package.no_such_name  # noqa: B018
    assert not hasattr(package, "no_such_name")
    with pytest.raises(ImportError):
        exec(f"from {package.__name__} import no_such_name")


def test_importing_the_packages_loads_neither_numpy_nor_opencv():
    code = ("import sys, mmv, mmv.calibration; "
            "heavy = ('numpy', 'cv2', 'scipy', 'mmv.session', 'mmv.calibration.geometry'); "
            "print(sorted(m for m in heavy if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
