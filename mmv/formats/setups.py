"""The two setups and the frames their X maps between (docs/formats.md, "Setups").

Kept apart from :mod:`mmv.formats.dataset` and free of imports, so that the CLI's choice lists come
from here without ``mmv --help`` loading numpy or OpenCV.
"""

from __future__ import annotations

SETUPS = ("eye_in_hand", "eye_to_hand")


def hand_eye_frames(setup: str) -> tuple[str, str]:
    """(parent, child) of X: ("end", "camera") eye-in-hand, ("base", "camera") eye-to-hand
    (docs/formats.md, "Setups")."""
    return ("end" if setup == "eye_in_hand" else "base"), "camera"
