"""Packages that mmv runs without, loaded only by the features that need them.

Open3D (point-cloud files) publishes wheels for CPython 3.10 to 3.12 only, so on 3.13 and
newer mmv installs without it (pyproject.toml's environment marker) and every other command
works; the features that need it say so in one line (:class:`mmv.errors.MissingFeature`).
"""

from __future__ import annotations

import sys
from types import ModuleType

from mmv.errors import MissingFeature

#: The Pythons Open3D publishes wheels for (its newest release, 0.20).
OPEN3D_PYTHONS = ((3, 10), (3, 12))


def load_open3d(feature: str) -> ModuleType:
    """The ``open3d`` module, or :class:`MissingFeature` naming ``feature`` and the fix.

    Importing Open3D also loads libGL, libgomp and libusb: a missing system library is an
    ``OSError`` at import, told apart from a missing package.
    """
    try:
        import open3d
    except ImportError as e:
        if e.name == "open3d":
            raise MissingFeature(f"{feature} needs Open3D, {_why_missing()}") from None
        raise MissingFeature(f"{feature} needs Open3D, which is installed but does not "
                             f"import ({e}); run `make setup` again") from None
    except OSError as e:
        raise MissingFeature(
            f"{feature} needs Open3D, which is installed but cannot load a system library "
            f"({e}); on Debian/Ubuntu: sudo apt-get install -y libgl1 libgomp1 libusb-1.0-0"
        ) from None
    return open3d


def _why_missing() -> str:
    (lo_major, lo_minor), (hi_major, hi_minor) = OPEN3D_PYTHONS
    here = sys.version_info[:2]
    if not (lo_major, lo_minor) <= here <= (hi_major, hi_minor):
        return (f"which publishes no wheels for Python {here[0]}.{here[1]} (only "
                f"{lo_major}.{lo_minor} to {hi_major}.{hi_minor}), so it is not installed; "
                f"set mmv up on Python {hi_major}.{hi_minor} (make clean setup "
                f"PYTHON=python{hi_major}.{hi_minor}) or leave the option out")
    return ("which is not installed in this environment; run `make setup` (or "
            "`pip install open3d`) or leave the option out")
