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
