"""mmv: monocular motion-stereo measurement and hand-eye calibration for pan/tilt platforms.

Conventions (frames, ``T_a_b``, units, pixel centre, kinematics): ``docs/conventions.md``.

The names a user calls are importable from here (``mmv.Session``, ``mmv.load_dataset``,
``mmv.synthesize``, ...), the computation's from :mod:`mmv.calibration`; docs/python.md
lists them, with a worked example. They are loaded on first use (PEP 562): the command line
imports this package, and ``import mmv`` may not load numpy or OpenCV.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from mmv.errors import (
        GeometryError,
        HardwareError,
        HardwareTimeout,
        InputError,
        MissingFeature,
        MmvError,
        OutputError,
        ParameterError,
    )
    from mmv.formats.calibration_file import Calibration, calibration_json, load_calibration
    from mmv.formats.dataset import Dataset, Station, load_dataset
    from mmv.measure import MeasureRun, TripleResult, measure_dataset
    from mmv.session import CalibrationRun, Session, calibrate_dataset
    from mmv.sim.synthetic import Outliers, SyntheticSession, synthesize
    from mmv.sim.world import SimConfig
    from mmv.sim.writer import simulate_session, write_session

__version__ = "0.1.0"

# Each public name, by the module (in this package) that defines it.
_MODULES: dict[str, tuple[str, ...]] = {
    "session": ("Session", "calibrate_dataset", "CalibrationRun"),
    "formats.dataset": ("load_dataset", "Dataset", "Station"),
    "formats.calibration_file": ("load_calibration", "Calibration", "calibration_json"),
    "measure": ("measure_dataset", "MeasureRun", "TripleResult"),
    "sim.world": ("SimConfig",),
    "sim.synthetic": ("synthesize", "SyntheticSession", "Outliers"),
    "sim.writer": ("simulate_session", "write_session"),
    "errors": ("MmvError", "InputError", "ParameterError", "GeometryError", "HardwareError",
               "HardwareTimeout", "OutputError", "MissingFeature"),
}
_EXPORTS: dict[str, str] = {name: module for module, names in _MODULES.items()
                            for name in names}
# Subpackages that ``mmv.NAME`` imports on first use, as ``import mmv.NAME`` would.
_SUBPACKAGES = ("calibration",)

__all__ = [
    "Session", "calibrate_dataset", "CalibrationRun",
    "load_dataset", "Dataset", "Station",
    "load_calibration", "Calibration", "calibration_json",
    "measure_dataset", "MeasureRun", "TripleResult",
    "SimConfig",
    "synthesize", "SyntheticSession", "Outliers",
    "simulate_session", "write_session",
    "MmvError", "InputError", "ParameterError", "GeometryError", "HardwareError",
    "HardwareTimeout", "OutputError", "MissingFeature",
]


def __getattr__(name: str) -> Any:
    """A public name, imported from its module on first use (and kept here after)."""
    if name in _SUBPACKAGES:
        return import_module(f"{__name__}.{name}")
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The module's names with the public ones not yet loaded."""
    return sorted({*globals(), *__all__})
