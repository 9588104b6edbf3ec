"""mmv: monocular motion-stereo measurement and hand-eye calibration for pan/tilt platforms.

Conventions (frames, ``T_a_b``, units, pixel centre, kinematics): ``docs/conventions.md``.
"""

__version__ = "0.1.0"
