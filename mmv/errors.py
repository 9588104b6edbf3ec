"""The one error hierarchy of mmv.

The CLI turns any :class:`MmvError` into a one-line message and exit status 2.
"""


class MmvError(Exception):
    """Base of every error mmv raises on purpose."""


class InputError(MmvError, ValueError):
    """A bad file, field or argument; the message names the file and the field."""


class ParameterError(InputError):
    """A bad argument of a library function. The message names the parameter; a CLI that
    knows which of its flags the parameter came from says so instead (:meth:`for_flag`)."""

    def __init__(self, parameter: str, value: object, problem: str):
        self.parameter, self.value, self.problem = parameter, value, problem
        super().__init__(f"{parameter}={value!r}: {problem}")

    def for_flag(self, flag: str) -> str:
        """The message as the user typed it: ``--flag VALUE: problem``."""
        return f"{flag} {self.value}: {self.problem}"


class GeometryError(MmvError):
    """Degenerate motions, too few groups, views too close: the message says what would fix it."""


class ModelMisfitError(GeometryError):
    """Too many stations stand out against the model of the platform and the noise: the data
    and the model disagree (an imperfect head, slipping encoders), not a few outliers."""


class HardwareError(MmvError, OSError):
    """A device refused a command, replied nonsense, or went away."""


class HardwareTimeout(HardwareError, TimeoutError):
    """A device did not answer in time."""


class OutputError(MmvError, OSError):
    """An output could not be written (no room, no permission, a folder that cannot be made);
    the target is left as it was."""


class MissingFeature(MmvError):
    """A feature needs an optional package that this installation lacks (Open3D, which has
    no wheels for every Python mmv runs on); the message says what to install or leave out."""
