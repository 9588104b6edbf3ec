"""The hand-eye methods: one registry, the names every command, report and benchmark takes.

Pure data, importable without OpenCV (``mmv --help`` lists the names). The dispatcher is
:meth:`mmv.session.Session.solve`; the solvers are in :mod:`.handeye` (the paper's),
:mod:`.opencv_handeye` (OpenCV's) and :mod:`.refine` (the joint MAP refinement).
"""

from __future__ import annotations

from dataclasses import dataclass

from mmv.errors import InputError


@dataclass(frozen=True)
class Method:
    """One hand-eye method.

    Attributes
    ----------
    name : what ``--method`` takes.
    family : ``"map"`` (the joint refinement on the corners), ``"paper"`` (Wang et al.'s
        screening and least squares), ``"opencv"`` (``cv2.calibrateHandEye``) or
        ``"robot_world"`` (``cv2.calibrateRobotWorldHandEye``: X and the board pose together).
    summary : one line for help texts and reports.
    needs_corners : works on detected corners, not on board poses.
    has_covariance : gives X's covariance.
    pure_rotations : solves a pan/tilt module's motions (rotations about one centre).
    """

    name: str
    family: str
    summary: str
    needs_corners: bool = False
    has_covariance: bool = False
    pure_rotations: bool = True


# In the order a result is chosen in when nothing says otherwise: the refinement (the most
# accurate, with its own uncertainty), the paper's method and its fallbacks, then OpenCV's.
REGISTRY: tuple[Method, ...] = (
    Method("refine", "map", "one maximum a posteriori problem over every corner, the board pose "
           "and each station's true pose, with the encoders or the robot as priors",
           needs_corners=True, has_covariance=True),
    Method("bm", "paper", "the paper's screening of the groups, then least squares"),
    Method("lm", "paper", "least squares on all groups, no screening"),
    Method("park", "opencv", "OpenCV's Park and Martin"),
    Method("tsai", "opencv", "OpenCV's Tsai and Lenz"),
    Method("horaud", "opencv", "OpenCV's Horaud and Dornaika"),
    Method("daniilidis", "opencv", "OpenCV's Daniilidis (dual quaternions)"),
    Method("shah", "robot_world", "OpenCV's robot-world solver of Shah"),
    Method("li", "robot_world", "OpenCV's robot-world solver of Li", pure_rotations=False),
    Method("andreff", "opencv", "OpenCV's Andreff", pure_rotations=False),
    Method("cm", "paper", "the paper's solution from one group, chosen by number"),
)
METHOD_NAMES: tuple[str, ...] = tuple(m.name for m in REGISTRY)
DEFAULT_METHOD = "refine"
# The default method on datasets of board poses (no corners for refine).
POSE_FALLBACK = "park"


def method(name: str) -> Method:
    """The registry's entry of ``name``.

    Raises
    ------
    InputError : ``name`` is no method, with the names there are.
    """
    for m in REGISTRY:
        if m.name == name:
            return m
    raise InputError(f"unknown method {name!r}; choose from {', '.join(METHOD_NAMES)}")


def names(family: str) -> tuple[str, ...]:
    """The names of one family, in registry order."""
    return tuple(m.name for m in REGISTRY if m.family == family)
