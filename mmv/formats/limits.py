"""The ranges of the numbers mmv reads from files and flags, each with why it lies where it
does: the one place a reader or an option takes its limits from.

Plain numbers and one small record, nothing imported that loads anything: the command
line's option types use it while ``mmv --help`` stays fast.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Range:
    """A closed interval of meaningful values, and what a value in it is.

    low, high : the bounds, in ``unit``.
    unit : "mm", "deg", ... (named in the refusal).
    what : what a value in range is, for the refusal ("a robot's angular precision").
    """

    low: float
    high: float
    unit: str
    what: str

    def holds(self, value: float) -> bool:
        """Whether ``value`` lies in the range (NaN never does)."""
        return bool(self.low <= value <= self.high)

    def refusal(self, value: float) -> str:
        """Why ``value`` is refused, in words: "20000 mm is no board's square (one is 0.01 to
        10000 mm)"."""
        return f"{value:g} {self.unit} is no {self.what} (one is {self})"

    def __str__(self) -> str:
        return f"{self.low:g} to {self.high:g} {self.unit}"


# --- lengths ---------------------------------------------------------------------------------

# A printed, etched or machined board's square. No board is made with squares under 10 um; a
# square given in metres (0.03 for 30 mm) still lies inside, and the board-size check warns
# with the likely unit. A square beyond 10 m is no board, and one in micrometres (30000 for
# 30 mm) lies beyond. The same range holds for a ChArUco board's markers.
SQUARE_MM = Range(0.01, 10000.0, "mm", "board's square")
MIN_SQUARE_MM, MAX_SQUARE_MM = SQUARE_MM.low, SQUARE_MM.high
# A translation mmv reads (a robot's pose, a board's in the camera, a hand-eye offset): 1 km
# is beyond every robot's reach and every camera's view of a board; a pose file in metres
# read as micrometres lands here, and 1e308 mm would overflow every product of two.
MAX_TRANSLATION_MM = 1e6

# --- angles ----------------------------------------------------------------------------------

# A pan/tilt reading is an angle of at most a turn either way.
MAX_JOINT_DEG = 360.0
# A theta-u (rotation vector) is a rotation of at most a turn: ViSP writes 0 to pi.
MAX_ROTATION_VECTOR_RAD = 2.0 * math.pi
# An encoder's resolution or a robot's angular precision (the screening's delta). Coarser
# than 10 deg, the interval theta_A +- 2 delta passes any motion of the paper's 10 deg steps:
# a figure beyond is a unit mistake (radians, arc minutes), not a robot. Finer than 1e-9 deg
# is none either (a 32-bit encoder's count is 8e-8 deg; exact simulations use 1e-9), and the
# refinement's prior weights 1/sigma^2 of much finer ones overflow.
ANGULAR_PRECISION_DEG = Range(1e-9, 10.0, "deg", "robot's or encoder's angular precision")
# How far a pan/tilt joint may end from where its encoder says, beyond the rounding (the
# refinement's prior): 0 (none) up to the same 10 deg.
MOTION_PRECISION_DEG = Range(0.0, ANGULAR_PRECISION_DEG.high, "deg",
                             "joint's motion precision")
# A robot's position precision per axis (the refinement's prior): industrial arms give
# 0.01 to 0.1 mm, the cheapest a few mm. Beyond 100 mm the flange is not where the robot says
# by a hand's width, and no hand-eye follows; under 1 nm no robot positions, and 0 would give
# the prior an infinite weight.
TRANSLATION_PRECISION_MM = Range(1e-6, 100.0, "mm", "robot's position precision")

# --- calibration files -----------------------------------------------------------------------

# calibration.json repeats X for other tools (hand_eye.q_xyzw, t_m beside R, t_mm). A tool
# that rounds writes them apart by less than these; further apart they are two calibrations.
REPEATED_ROTATION_DEG = 0.01
REPEATED_TRANSLATION_MM = 0.01

# --- images and lenses -----------------------------------------------------------------------

# OpenCV's distortion coefficients of real lenses stay within a few hundred (the rational
# model's k4..k6 included); beyond this the undistortion does not converge.
MAX_DISTORTION = 1e4
# Larger than any camera sensor; a size beyond it is a broken file, not a camera.
MAX_IMAGE_SIDE_PX = 65535

# --- the simulator ---------------------------------------------------------------------------

# Groups (and measure triples) of a simulated session: each is three rendered 720x576 views,
# so 1000 are 3000 images, about a gigabyte and minutes of rendering, more than any capture
# session holds; a count beyond is a typo that would run for days.
MAX_SIM_GROUPS = 1000
# Views for the intrinsics: OpenCV's calibration takes minutes on a thousand.
MAX_SIM_INTRINSICS_IMAGES = 1000
# Occluders per hidden station: each bar hides a fifth to a half of the board, and at least
# 30 % must stay in view, so beyond a few no placement is found (after 1000 tries each).
MAX_SIM_OCCLUDERS = 10

# The simulator's imperfect heads: generous beyond any machined head (a few mm of axis
# offset, a degree of skew, a thousand ppm of encoder scale, a degree of backlash), small
# enough that the ideal model is still the right start.
MAX_AXIS_OFFSET_MM = 50.0
MAX_AXIS_SKEW_DEG = 5.0
MAX_ENCODER_SCALE_PPM = 1e4
MAX_BACKLASH_DEG = 2.0
