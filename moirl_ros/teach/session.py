"""The teaching cycle: who holds the arm, what is recorded, and how fast corrections act.

:class:`TeachSession` is the state machine behind the page's buttons and the teach_ui
node's services (docs/teaching.md#the-teaching-cycle). It calls the other nodes through an
:class:`Actions` object and never waits for them: each action is a request whose answer the
caller reports. No ROS in here.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
import enum
import statistics
import time
from typing import Protocol

__all__ = ['Actions', 'Answer', 'Mode', 'TeachSession']


class Mode(enum.Enum):
    """Who holds the arm and whether a take is being recorded."""

    #: sim_node holds the arm where it is; nobody commands it.
    IDLE = 'idle'
    #: The person holds the arm (hand-guiding controller), nothing is recorded.
    GUIDING = 'guiding'
    #: The person holds the arm and the recorder records the take.
    RECORDING = 'recording'
    #: The learner MPC runs the task with the current weights.
    EXECUTING = 'executing'
    #: The person took the arm from the MPC: the correction is recorded as a new take.
    CORRECTING = 'correcting'


#: Modes in which the person holds the arm.
PERSON_HOLDS = (Mode.GUIDING, Mode.RECORDING, Mode.CORRECTING)


class Actions(Protocol):
    """Requests to the other nodes; each returns at once (the answer comes later)."""

    def record_start(self) -> None: ...     # demo_recorder ~/start
    def record_stop(self) -> None: ...      # demo_recorder ~/stop
    def learn(self) -> None: ...            # irl_node ~/learn
    def undo(self) -> None: ...             # irl_node ~/undo
    def sim_reset(self) -> None: ...        # sim_node ~/reset: the arm at the scene's start
    def mpc_enable(self, on: bool) -> None: ...    # mpc_node ~/enable
    def guide_enable(self, on: bool) -> None: ...  # hand_guide ~/enable


@dataclass(frozen=True)
class Answer:
    """What a request to the session did.

    Attributes:
        accepted: the session acted on it.
        message: what it did, or why not.
    """

    accepted: bool
    message: str


@dataclass
class _Correction:
    end: float                       # wall time the person let go (s)
    weights: Sequence[float] | None  # what the MPC acted on before


@dataclass
class TeachSession:
    """The teaching cycle (docs/teaching.md#the-teaching-cycle).

    Args:
        actions: the requests to the other nodes.
        clock: wall time in s, the clock of the stamps that :meth:`on_active_weights` gets
            (the nodes' ROS clock, system time).
    """

    actions: Actions
    clock: Callable[[], float] = time.time
    mode: Mode = Mode.IDLE
    #: Seconds from the end of each correction to the MPC acting on new weights.
    correction_latencies: list[float] = field(default_factory=list)
    _correction: _Correction | None = None
    _active: Sequence[float] | None = None

    # ------------------------------------------------------------------ buttons
    def record(self) -> Answer:
        """Record: the person holds the arm (MPC off, compliance on) and the take starts."""
        if self.mode in (Mode.RECORDING, Mode.CORRECTING):
            return Answer(False, 'already recording: Stop first')
        if self.mode is Mode.EXECUTING:
            self.actions.mpc_enable(False)
        if self.mode not in PERSON_HOLDS:
            self.actions.guide_enable(True)
        self.actions.record_start()
        self.mode = Mode.RECORDING
        return Answer(True, 'recording: drag the handle, then Stop')

    def stop(self) -> Answer:
        """Stop: the take ends and goes to the learner; the person keeps the arm."""
        if self.mode is Mode.CORRECTING:
            return self.release()
        if self.mode is not Mode.RECORDING:
            return Answer(False, 'not recording: Record first')
        self.actions.record_stop()
        self.mode = Mode.GUIDING
        return Answer(True, 'take recorded: Learn, or Execute to see the current weights')

    def learn(self) -> Answer:
        """Learn: the learner learns on over all takes from the current weights."""
        self.actions.learn()
        return Answer(True, 'learning over all takes')

    def undo(self) -> Answer:
        """Undo: the learner goes back to the weights before the current ones."""
        self.actions.undo()
        return Answer(True, 'undo requested')

    def execute(self) -> Answer:
        """Execute: the arm back at the start, the MPC runs the task with the current weights."""
        if self.mode in (Mode.RECORDING, Mode.CORRECTING):
            return Answer(False, 'recording a take: Stop first')
        if self.mode in PERSON_HOLDS:
            self.actions.guide_enable(False)
        self.actions.sim_reset()
        self.actions.mpc_enable(True)
        self.mode = Mode.EXECUTING
        return Answer(True, 'executing with the current weights: grab the handle to correct')

    def reset(self) -> Answer:
        """Reset: the arm back at the start, held by the simulator; nobody commands it."""
        if self.mode in (Mode.RECORDING, Mode.CORRECTING):
            return Answer(False, 'recording a take: Stop first')
        if self.mode in PERSON_HOLDS:
            self.actions.guide_enable(False)
        if self.mode is Mode.EXECUTING:
            self.actions.mpc_enable(False)
        self.actions.sim_reset()
        self.mode = Mode.IDLE
        return Answer(True, 'the arm is back at the start')

    # ------------------------------------------------------------------ the handle
    def grab(self) -> Answer:
        """Hand the arm to the person who grabbed the handle (during Execute: a correction)."""
        if self.mode is Mode.EXECUTING:
            self.actions.mpc_enable(False)
            self.actions.guide_enable(True)
            self.actions.record_start()
            self.mode = Mode.CORRECTING
            return Answer(True, 'correction: you have the arm, the MPC waits')
        if self.mode is Mode.IDLE:
            self.actions.guide_enable(True)
            self.mode = Mode.GUIDING
            return Answer(True, 'you have the arm (not recording)')
        return Answer(False, 'you already have the arm')

    def release(self) -> Answer:
        """End a correction as the person lets go: it is learned from, the MPC takes over."""
        if self.mode is not Mode.CORRECTING:
            return Answer(False, 'no correction to end')
        self.actions.record_stop()
        self.actions.guide_enable(False)
        self.actions.mpc_enable(True)
        self._correction = _Correction(end=self.clock(), weights=self._active)
        self.mode = Mode.EXECUTING
        return Answer(True, 'correction recorded: the MPC takes over and learns from it')

    # ------------------------------------------------------------------ from the nodes
    def on_active_weights(self, stamp: float, values: Sequence[float]) -> float | None:
        """mpc_node acts on weights ``values`` since ``stamp`` (s, the clock's time base).

        Returns:
            The correction's latency (s) when these are the first new weights the MPC acts on
            after the end of a correction, else None.
        """
        values = [float(v) for v in values]
        correction, self._active = self._correction, values
        if correction is None or stamp < correction.end or values == correction.weights:
            return None
        self._correction = None
        latency = stamp - correction.end
        self.correction_latencies.append(latency)
        return latency

    def latency_text(self) -> str:
        """'correction -> MPC on new weights: last 0.62 s, median 0.70 s over 3'."""
        if not self.correction_latencies:
            return ('correction -> MPC on new weights: waiting' if self._correction else
                    'correction -> MPC on new weights: no correction yet')
        last = self.correction_latencies[-1]
        median = statistics.median(self.correction_latencies)
        return (f'correction -> MPC on new weights: last {last:.2f} s, median {median:.2f} s '
                f'over {len(self.correction_latencies)}')
