"""Every error ftcollect raises, by area. Each message says what to do about it.

The command line turns any FtcollectError into a one-line message and exit status 1, so a
user never sees a traceback for something they can fix; anything else is a bug.
"""


class FtcollectError(Exception):
    """Base class of all ftcollect errors."""


# -- robot descriptions, the robot and the simulator -------------------------------------
class RobotDescriptionError(FtcollectError):
    """A robot description, tool or scene configuration is missing or inconsistent."""


class SetpointError(FtcollectError):
    """A setpoint was refused: beyond a joint position or velocity limit, or malformed."""


class RobotStateError(FtcollectError):
    """The robot was used in a state that does not allow it (not connected, closed, ...)."""


class SimulationError(FtcollectError):
    """The simulator cannot run as configured (control period, simulated hands)."""


# -- planning ------------------------------------------------------------------------------
class IKError(FtcollectError):
    """No inverse-kinematics solution: out of reach, beyond the limits, near a singularity."""


class IKClassError(FtcollectError):
    """An IK class file is malformed, or a class id is unknown."""


class PlanningError(FtcollectError):
    """No collision-free path was found (start or goal invalid, or the time limit ran out)."""


class TimingError(FtcollectError):
    """A path cannot be time-parametrized as asked (limits, fractions, period)."""


# -- control and collection ----------------------------------------------------------------
class ControlError(FtcollectError):
    """A force controller is configured or used in a way it cannot work (gains, wrench source)."""


class RecipeError(FtcollectError):
    """A recipe cannot run as configured."""


class Interrupted(BaseException):
    """Ctrl-C or SIGTERM asked the run to stop (collect/interrupt.py). Not an error of the
    input, so not an FtcollectError: nothing that handles errors may swallow it. The episode
    it reaches ends with stop "interrupted", its log whole."""

    def __init__(self, signal_name: str) -> None:
        super().__init__(signal_name)
        self.signal_name = signal_name


# -- real robots and sensors (hardware/) --------------------------------------------------------
class SensorError(FtcollectError):
    """A force/torque sensor cannot be reached, or answers outside its protocol."""


class HardwareAddressError(FtcollectError):
    """A --robot or --ft address that names no backend ftcollect has, or is malformed."""


class OperatorError(FtcollectError):
    """The person at a real robot did not answer a prompt the recipe must wait for."""


class Ros2RobotFileError(FtcollectError):
    """A ROS 2 robot file (`--robot ros2:FILE`, hardware/ros2/robot_file.py) that is malformed,
    or asks for what ftcollect cannot do yet; the message names the file, the key and what to
    write instead."""


class HardwareFault(FtcollectError):
    """A real robot's run stopped on a fault its watchdog caught (a late or missed control
    cycle, a lost connection, a stale F/T sample): the arm was stopped under control and the
    episode's log closed with the reason; the run does not go on to the next episode."""


class RealtimeError(FtcollectError):
    """The kernel refused the real-time scheduling asked for (hardware/realtime.py)."""


class DdsError(FtcollectError):
    """ROS 2 over DDS (hardware/ros2/): a setting that is not valid (ROS_DOMAIN_ID that is not
    a domain id 0–232, a topic name that is not an absolute ROS name), or a DDS entity Cyclone
    DDS would not create; the message says what to set or check."""


class BcapError(FtcollectError):
    """A Denso controller answered a b-CAP call with a failure HRESULT (high bit set), or a
    value cannot go into or come out of a b-CAP VARIANT. Carries the code (`hresult`, unsigned;
    `hex`), its name where DENSO's sources define one, and the controller's text where given."""

    def __init__(self, hresult: int, text: str = "", name: str = "") -> None:
        self.hresult = hresult & 0xFFFFFFFF
        self.hex = f"0x{self.hresult:08X}"
        self.name = name
        self.text = text
        label = f"{self.hex} ({name})" if name else self.hex
        super().__init__(f"b-CAP HRESULT {label}" + (f": {text}" if text else ""))


class BcapProtocolError(BcapError):
    """Bytes that are not a well-formed b-CAP packet (bad SOH, EOT or length, a truncated or
    overlong argument): the stream can no longer be trusted; close the connection and reconnect."""

    def __init__(self, what: str) -> None:
        super().__init__(0x80010000, f"not a well-formed b-CAP packet: {what}; close the connection "
                         "and reconnect (is the peer a b-CAP server?)", "E_INVALIDPACKET")
        self.what = what


class BcapConnectionError(BcapError):
    """The TCP connection to a Denso controller could not be opened, or was lost (the peer
    closed it, reset it, or sent nothing for the client's timeout). The message says what
    happened and what to check; the client is closed and must connect again. `hresult` is
    E_TIMEOUT (0x80000900) for a timeout and E_NOT_CONNECTED (0x80000902) otherwise, the
    codes DENSO's sources name for them."""

    def __init__(self, what: str, *, timeout: bool = False) -> None:
        if timeout:
            super().__init__(0x80000900, what, "E_TIMEOUT")
        else:
            super().__init__(0x80000902, what, "E_NOT_CONNECTED")
        Exception.__init__(self, what)          # the message is the sentence itself, not the code
        self.what = what


# -- logs ------------------------------------------------------------------------------------
class LogError(FtcollectError):
    """A log cannot be written or read as an ftcollect log (missing, damaged, foreign, or of
    a log schema this version does not read)."""


class TruncatedLogError(LogError):
    """A log was cut short (a crash, a kill): it has no summary; `ftcollect recover` salvages it."""


class RecoveryError(LogError):
    """A log cut short cannot be recovered."""


class EmptyLogError(RecoveryError):
    """A log cut short before its first chunk was complete: it holds no frame to salvage."""


class NoFramesError(LogError):
    """A whole log that holds no frame: its run stopped before its first recorded frame (a
    fault or a refusal during the unrecorded move to the start); its events say why."""


# -- datasets --------------------------------------------------------------------------------
class MappingError(FtcollectError):
    """A topic mapping does not fit the bag."""


class SignalError(FtcollectError):
    """Derived signals cannot be computed as asked (a filter cut-off at or above Nyquist)."""


class ReleaseError(FtcollectError):
    """A release cannot be written or read."""


class EffortMismatchError(ReleaseError):
    """The inputs of one release config hold different effort quantities (motor currents from
    some, joint torques from others): the message names the inputs of each and says to
    convert them into separate releases."""


# -- training and estimators -----------------------------------------------------------------
class DataError(FtcollectError):
    """A release, config or split cannot feed training as asked."""


class DynamicsError(FtcollectError):
    """The model-based estimator's dynamics cannot be built or used as asked (dynamics/)."""


class ModelConfigError(FtcollectError):
    """A model description is inconsistent (kind, sizes, window)."""


class TrainError(FtcollectError):
    """Training or evaluation cannot run as asked."""


class CheckpointError(FtcollectError):
    """A run directory is not a usable checkpoint, or does not fit the data it is given."""


class ExportError(FtcollectError):
    """A model cannot be exported as asked."""


class EstimatorError(FtcollectError):
    """An exported estimator cannot be loaded or run."""


class ExperimentError(FtcollectError):
    """An experiment cannot run as asked, or its outputs cannot be read."""


class LiveError(FtcollectError):
    """The live viewer's server cannot start as asked (--live)."""


class ExecutorError(FtcollectError):
    """A run cannot be spread as asked (--executor): Ray is not installed, its cluster cannot
    be reached, or an output URL names a file system fsspec cannot open."""
