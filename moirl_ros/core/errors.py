"""Every exception the package raises, in one place."""


class MoirlError(Exception):
    """Base class of all moirl_ros errors."""


class InvalidDemonstrationError(MoirlError, ValueError):
    """A demonstration is malformed: shapes, non-finite values, too few knots, dt."""


class InvalidWeightsError(MoirlError, ValueError):
    """Cost weights are negative, non-finite, of the wrong length or unknown by name."""


class InvalidSceneError(MoirlError, ValueError):
    """A scene or task description is malformed or physically impossible."""


class SolverDivergedError(MoirlError, RuntimeError):
    """The optimal control solver diverged or returned non-finite values."""


class UnknownRobotError(MoirlError, KeyError):
    """A robot name that no loader knows."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ''


class InvalidOptionsError(MoirlError, ValueError):
    """Algorithm options are out of range or inconsistent."""


class LearningFinishedError(MoirlError, RuntimeError):
    """A learner was stepped after it terminated (add a demonstration to continue)."""


class InvalidCommandError(MoirlError, ValueError):
    """A joint command (e.g. an effort vector) has the wrong length or non-finite values."""


class RenderError(MoirlError, RuntimeError):
    """Offscreen rendering is unavailable (no EGL / OSMesa) or failed."""


class BagError(MoirlError):
    """A rosbag2 bag cannot be read or written; the message names the file and the problem."""


class BagMetadataError(BagError):
    """A bag's metadata.yaml is missing, unreadable or inconsistent with its storage files."""


class BagStorageError(BagError):
    """A bag uses a storage plugin (or compression) that the project cannot read or write."""


class BagCorruptError(BagError):
    """A storage file of a finished bag is truncated or its records cannot be decoded."""


class BagTopicError(BagError, LookupError):
    """A topic the caller needs is missing from a bag or holds no messages."""


class BagMessageTypeError(BagError, TypeError):
    """A topic of a bag carries another message type than the one expected."""


class BagWriteError(BagError):
    """A bag cannot be created or written (it exists already, unknown type, closed writer)."""


class InvalidJointStateError(InvalidDemonstrationError):
    """A JointState sample is malformed: lengths, NaN, unknown or missing joints, stamps.

    A subclass of InvalidDemonstrationError: a bad sample is a bad piece of a demonstration.
    """
