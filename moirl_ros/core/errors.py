"""Every exception the package raises, in one place."""

from __future__ import annotations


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
    """Algorithm options are out of range or inconsistent.

    Attributes:
        option: the name of the one option at fault, or None (e.g. an unknown algorithm).
        requirement: what that option must be ('>= 1'), or None.
        value: the value refused, or None.
    """

    def __init__(self, message: str, *, option: str | None = None,
                 requirement: str | None = None, value=None):
        super().__init__(message)
        self.option = option
        self.requirement = requirement
        self.value = value

    @classmethod
    def out_of_range(cls, owner: str, option: str, value,
                     requirement: str) -> 'InvalidOptionsError':
        """Return 'OWNER: OPTION must be REQUIREMENT, got VALUE', with the three attributes set.

        With them, a caller that takes the option under another name (a ROS parameter, a
        command-line flag) can say it in its own words.
        """
        return cls(f'{owner}: {option} must be {requirement}, got {value!r}', option=option,
                   requirement=requirement, value=value)

    def renamed(self, option: str, *, kind: str = '',
                requirement: str | None = None) -> 'InvalidOptionsError':
        """Return this error about the same value, of the option as a caller names it.

        The option as a caller names it: 'moirl.max_trials' with kind 'parameter ',
        '--max-knots'; the message reads 'KINDOPTION must be REQUIREMENT, got VALUE';
        ``requirement`` rewords the requirement too. Only for an error about one option
        (``option`` set).
        """
        requirement = self.requirement if requirement is None else requirement
        return type(self)(f'{kind}{option} must be {requirement}, got {self.value!r}',
                          option=option, requirement=requirement, value=self.value)


class LearningFinishedError(MoirlError, RuntimeError):
    """A learner was stepped after it terminated (add a demonstration to continue)."""


class InvalidCommandError(MoirlError, ValueError):
    """A joint command (e.g. an effort vector) has the wrong length or non-finite values."""


class OutputWriteError(MoirlError, OSError):
    """A result file (``--json``, ``--png``, a report) could not be written.

    For example: disk full, a path that exists only to the check (``/proc``), permissions
    changed meanwhile.
    """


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


class RecordingInterruptedError(InvalidDemonstrationError):
    """The joint stream broke (a gap longer than max_gap) during a motion, or just before one.

    That motion cannot be recorded from rest to rest.
    """


class InvalidJointStateError(InvalidDemonstrationError):
    """A JointState sample is malformed: lengths, NaN, unknown or missing joints, stamps.

    A subclass of InvalidDemonstrationError: a bad sample is a bad piece of a demonstration.
    """
