"""The simulator's truth file ``truth.json`` (``mmv-truth/1``), read back: the true X and the
board's corners in the base frame, for ``mmv compare`` and the benchmarks."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mmv.formats.dataset import check_format
from mmv.formats.fields import FieldReader
from mmv.formats.files import read_json

Array = NDArray[np.float64]


TRUTH_FORMAT = "mmv-truth/1"


@dataclass(frozen=True)
class Truth:
    """What the report and ``mmv compare`` use of a simulator's ``truth.json``, checked.

    Attributes
    ----------
    X : (4, 4) the true hand-eye transform.
    corners_base_mm : (N, 3) every board corner in the base, mm; None when the file has none.
    """

    X: Array
    corners_base_mm: Array | None


def load_truth(path: Path) -> Truth:
    """Read a ``truth.json`` (docs/formats.md, "truth.json"): its ``hand_eye`` must be a
    rotation and translation, its ``corners_base_mm`` finite (N, 3) numbers.

    The contract promises at least ``hand_eye``; a ``format`` is checked where there is one,
    so a truth file another tool wrote without it is read all the same."""
    path = Path(path)
    raw = read_json(path, "truth file")
    if "format" in raw:
        check_format(raw.get("format"), TRUTH_FORMAT, path)
    r = FieldReader(path)
    X = r.pose(raw, "hand_eye", "")
    corners = raw.get("corners_base_mm")
    if corners is not None:
        n = len(corners) if isinstance(corners, list) else 0
        corners = r.matrix(corners, "corners_base_mm", (n, 3))
    return Truth(X, corners)
