"""The root of every error ftcollect raises. Each message says what to do about it."""


class FtcollectError(Exception):
    """Base class of all ftcollect errors."""


class RobotDescriptionError(FtcollectError):
    """A robot description, tool or scene configuration is missing or inconsistent."""


class SetpointError(FtcollectError):
    """A setpoint was refused: beyond a joint position or velocity limit, or malformed."""


class RobotStateError(FtcollectError):
    """The robot was used in a state that does not allow it (not connected, closed, ...)."""
