"""Motion segmentation: still, move, still, with a threshold above the noise floor."""

from __future__ import annotations

import collections
import dataclasses
import math
from typing import Any

from moirl_ros.core.errors import InvalidOptionsError, RecordingInterruptedError
from moirl_ros.core.recording.samples import SampleBuffer, Samples
import numpy as np

__all__ = ['CONTEXT_S', 'MotionSegmenter', 'NOISE_FLOOR_FACTOR', 'NOISE_SAMPLES',
           'SegmenterStatus', 'SPEED_WINDOW_MIN_SAMPLES', 'SPEED_WINDOW_S', 'local_speed',
           'position_noise']


#: Shortest window (s) and fewest samples of the segmenter's local linear speed fit.
SPEED_WINDOW_S = 0.05
SPEED_WINDOW_MIN_SAMPLES = 5
#: The segmenter's threshold is at least this many standard deviations of the speed that
#: the measured position noise alone makes (the max over 7 joints of a Gaussian exceeds 5
#: standard deviations about once in 250 000 samples).
NOISE_FLOOR_FACTOR = 5.0
#: Samples (the latest) over which the position noise is estimated.
NOISE_SAMPLES = 200
#: Samples kept before a motion's start and handed to the estimator with it: the spline
#: needs the rest before the motion to place the start (s).
CONTEXT_S = 0.2


def position_noise(q: np.ndarray) -> np.ndarray:
    """(n,) standard deviation of the white noise on positions sampled at a steady rate.

    From third differences, which cancel any quadratic motion and keep 20 sigma^2 of white
    noise; their median absolute deviation ignores the few that a dropped sample or a
    motion's jerk makes large. Stamps do not enter: their jitter does not bias it.

    Args:
        q: (K, n) positions in arrival order.

    Returns:
        (n,) noise (rad); zeros for fewer than 8 samples.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[0] < 8:
        return np.zeros(q.shape[1] if q.ndim == 2 else 0)
    d3 = np.diff(q, n=3, axis=0)
    mad = np.median(np.abs(d3 - np.median(d3, axis=0)), axis=0)
    return 1.4826 * mad / math.sqrt(20.0)


def local_speed(times: np.ndarray, q: np.ndarray, noise: np.ndarray | None = None
                ) -> tuple[float, float]:
    """Largest joint speed of a local linear fit, and the speed the noise alone makes.

    Args:
        times: (K,) sample times (s), K >= 2, not all equal.
        q: (K, n) positions.
        noise: (n,) position noise (rad), or None for none.

    Returns:
        (max_j |slope_j|, max_j noise_j / sqrt(sum (t - mean t)^2)), both rad/s.
    """
    dt = times - times.mean()
    stt = float(dt @ dt)
    if stt <= 0.0:
        return 0.0, 0.0
    slope = dt @ (q - q.mean(axis=0)) / stt
    floor = 0.0 if noise is None or not noise.size else float(noise.max()) / math.sqrt(stt)
    return float(np.max(np.abs(slope))) if slope.size else 0.0, floor


class _LineSums:
    """Running sums of a least-squares line through samples (t, q): count, t, t^2, q, t q."""

    def __init__(self) -> None:
        self.n = 0.0
        self.t = 0.0
        self.tt = 0.0
        self.q: np.ndarray | float = 0.0
        self.tq: np.ndarray | float = 0.0
        self.updates = 0

    @classmethod
    def of(cls, samples) -> '_LineSums':
        sums = cls()
        for t, q in samples:
            sums.add(t, q)
        return sums

    def add(self, t: float, q: np.ndarray, sign: float = 1.0) -> None:
        self.n += sign
        self.t += sign * t
        self.tt += sign * t * t
        self.q = self.q + sign * q
        self.tq = self.tq + (sign * t) * q

    def speed(self, noise: np.ndarray) -> tuple[float, float]:
        """As :func:`local_speed` of the samples summed."""
        stt = self.tt - self.t * self.t / self.n
        if stt <= 0.0:
            return 0.0, 0.0
        slope = (self.tq - self.t * self.q / self.n) / stt
        floor = float(noise.max()) / math.sqrt(stt) if noise.size else 0.0
        return float(np.max(np.abs(slope))), floor


@dataclasses.dataclass(frozen=True)
class SegmenterStatus:
    """What the segmenter sees, for a user told why nothing is recorded.

    Attributes:
        state: MotionSegmenter.SETTLING, ARMED or MOVING.
        since: time (s, the stream's clock) the state was entered, or None before a sample.
        last: time of the latest sample, or None.
        speed: latest speed of the local fit (rad/s), or None while it has too few samples.
        threshold: speed above which the arm moves (rad/s): the larger of the parameter and
            NOISE_FLOOR_FACTOR x noise_floor.
        noise_floor: speed (rad/s) the measured position noise alone makes.
        position_noise: largest joint's position noise (rad).
    """

    state: str
    since: float | None
    last: float | None
    speed: float | None
    threshold: float
    noise_floor: float
    position_noise: float

    @property
    def waited(self) -> float:
        """Time (s) in this state, 0 before a sample."""
        return 0.0 if self.since is None or self.last is None else self.last - self.since


class MotionSegmenter:
    """Finds the start and the stop of a motion in a stream of joint samples.

    The arm must first be still for ``still_time`` (so a recorder started while the arm is
    moving never records half a motion). The speed of a sample is the largest joint speed
    of a linear fit to the positions of the last ``speed_window`` seconds (at least
    SPEED_WINDOW_MIN_SAMPLES samples): differentiated sample to sample, encoder noise alone
    would look like motion. The arm moves while that speed exceeds the threshold, the larger
    of ``velocity_threshold`` and NOISE_FLOOR_FACTOR times the speed the measured position
    noise makes (:func:`position_noise`, measured while the arm is not recording). A motion
    stops once the speed has stayed at or below the threshold for ``still_time``.

    A recorded motion is returned with CONTEXT_S of the samples before it and its still
    tail, and its ``span`` from the start of the fit window that saw it move to its first
    still sample; :func:`motion_span` then finds both ends on the smoothed signal. The
    segmenter re-arms at once: the tail was still long enough.

    With ``max_gap``, a stream that breaks for longer (a source restarted, a lost link) ends
    what it interrupts: a motion in progress is dropped, and a motion already under way when
    the speed is known again after the gap (its start was never seen) is not recorded;
    either way update() raises RecordingInterruptedError and the arm must be still for
    still_time again. A gap while the arm is still changes nothing.

    Args:
        velocity_threshold: speed (rad/s) above which the arm moves, > 0.
        still_time: time (s) the arm must stay still to end (and arm) a motion, > 0.
        max_gap: largest time (s) between samples of a motion, > 0; None: no check (the
            recording's validation still rejects a motion with a gap).
        speed_window: length (s) of the speed fit, > 0.
    """

    SETTLING = 'settling'  #: waiting for the arm to be still for still_time
    ARMED = 'armed'  #: still; the next moving sample starts a recording
    MOVING = 'moving'  #: recording

    def __init__(self, *, velocity_threshold: float, still_time: float,
                 max_gap: float | None = None, speed_window: float = SPEED_WINDOW_S) -> None:
        checked = [('velocity_threshold', velocity_threshold), ('still_time', still_time),
                   ('speed_window', speed_window)]
        if max_gap is not None:
            checked.append(('max_gap', max_gap))
        for name, value in checked:
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InvalidOptionsError(f'{name} must be a positive number, got {value!r}')
        self.velocity_threshold = float(velocity_threshold)
        self.still_time = float(still_time)
        self.max_gap = None if max_gap is None else float(max_gap)
        self.speed_window = float(speed_window)
        self._buffer = SampleBuffer()
        self._window: collections.deque = collections.deque()       # (t, q) of the fit
        self._sums = _LineSums()
        self._t_ref = 0.0
        self._noise_q: collections.deque = collections.deque(maxlen=NOISE_SAMPLES)
        self._noise = np.zeros(0)
        self._noise_age = 0
        self._noise_floor = 0.0
        self._speed: float | None = None
        self._last_t: float | None = None
        self.abort()

    @property
    def state(self) -> str:
        """One of SETTLING, ARMED, MOVING."""
        return self._state

    @property
    def recording(self) -> bool:
        """Whether a motion is being recorded."""
        return self._state == self.MOVING

    @property
    def duration(self) -> float:
        """Length (s) of the recording in progress, 0 when not recording."""
        return self._buffer.duration if self.recording else 0.0

    @property
    def threshold(self) -> float:
        """Speed (rad/s) above which the arm moves, noise floor included."""
        return max(self.velocity_threshold, NOISE_FLOOR_FACTOR * self._noise_floor)

    def status(self) -> SegmenterStatus:
        """Return what the segmenter sees now."""
        return SegmenterStatus(
            state=self._state, since=self._since, last=self._last_t, speed=self._speed,
            threshold=self.threshold, noise_floor=self._noise_floor,
            position_noise=float(self._noise.max()) if self._noise.size else 0.0)

    def abort(self) -> None:
        """Drop any recording in progress; wait for the arm to be still again before arming."""
        self._enter(self.SETTLING)
        self._still_since: float | None = None
        self._first_still: float | None = None
        self._moved_from: float | None = None
        self._buffer.clear()
        self._context: collections.deque = collections.deque()
        self._clear_window()
        self._speed = None
        self._unseen_gap: float | None = None   # a gap after which no speed is known yet

    def _clear_window(self) -> None:
        self._window.clear()
        self._sums = _LineSums()

    def _enter(self, state: str) -> None:
        self._state = state
        self._since = self._last_t

    def _interrupt(self, sample: tuple, moving: bool, gap: float, where: str) -> None:
        """Wait for stillness again from ``sample`` on, and raise RecordingInterruptedError."""
        window = list(self._window)
        self.abort()
        if window:
            self._t_ref = window[0][0]
            self._window.extend(window)
            self._sums = _LineSums.of([(s[0] - self._t_ref, s[1]) for s in window])
        self._still_since = None if moving else float(sample[0])
        self._remember(sample)
        raise RecordingInterruptedError(
            f'no joint state for {gap:.3f} s (more than max_gap {self.max_gap:g} s) {where}; '
            f'the arm must be still for {self.still_time:g} s before the next recording')

    def _remember(self, sample: tuple) -> None:
        """Keep a sample as context for the next motion (the last CONTEXT_S of them)."""
        self._context.append(sample)
        while self._context and self._context[0][0] < sample[0] - CONTEXT_S:
            self._context.popleft()

    def _fit_speed(self, t: float, q: np.ndarray) -> float | None:
        """Speed of the local fit with this sample, or None while it has too few samples.

        The fit's sums are kept as samples enter and leave the window (a fast stream would
        otherwise spend a third of a core here), recomputed now and then against round-off.
        """
        window = self._window
        if not window:
            self._t_ref = t
        window.append((t, q))
        self._sums.add(t - self._t_ref, q)
        while len(window) > SPEED_WINDOW_MIN_SAMPLES and window[0][0] < t - self.speed_window:
            old_t, old_q = window.popleft()
            self._sums.add(old_t - self._t_ref, old_q, sign=-1.0)
        self._sums.updates += 1
        if self._sums.updates >= 500:
            self._t_ref = window[0][0]
            self._sums = _LineSums.of([(s[0] - self._t_ref, s[1]) for s in window])
        if self._state != self.MOVING:
            self._noise_q.append(q)
            self._noise_age += 1
            if self._noise_age >= 10 or not self._noise.size:
                self._noise = position_noise(np.array(self._noise_q))
                self._noise_age = 0
        if len(window) < SPEED_WINDOW_MIN_SAMPLES:
            return None
        speed, self._noise_floor = self._sums.speed(self._noise)
        return speed

    def update(self, t: float, q: np.ndarray, v: np.ndarray | None = None,
               tau: np.ndarray | None = None, payload: Any = None) -> Samples | None:
        """Feed one sample; returns the recorded motion when this sample completes one.

        Args:
            t: sample time (s), increasing from call to call.
            q: (n,) positions.
            v: (n,) measured velocities, or None (kept with the samples).
            tau: (n,) measured efforts, or None.
            payload: anything to carry along (returned in Samples.payloads).

        Returns:
            The motion's samples (CONTEXT_S of rest before it to its still tail, with its
            span), or None.

        Raises:
            RecordingInterruptedError: with max_gap, this sample came after a gap that broke
                a motion (see the class); the sample is taken, as the first of a new wait
                for the arm to be still.
        """
        q = np.asarray(q, dtype=float)
        t = float(t)
        gap = t - self._last_t if self._last_t is not None else 0.0
        broke = self.max_gap is not None and gap > self.max_gap
        self._last_t = t
        if self._since is None:
            self._since = t
        if broke:
            self._clear_window()                # no speed across the gap
            self._unseen_gap = gap
        sample = (t, q, v, tau, payload)
        if broke and self._state == self.MOVING:
            self._interrupt(sample, True, gap, 'in the middle of a motion: the motion is '
                            'dropped')
        self._speed = speed = self._fit_speed(t, q)
        if speed is None:                       # too few samples since the start or a gap
            self._still_since = None
            self._remember(sample)
            return None
        moving = speed > self.threshold
        after_gap, self._unseen_gap = self._unseen_gap, None
        if self._state == self.ARMED and moving and after_gap is not None:
            self._interrupt(sample, moving, after_gap, 'and the arm was moving when they '
                            'resumed: that motion is not recorded (its start was not seen)')
        if self._state == self.SETTLING:
            if moving:
                self._still_since = None
            else:
                self._still_since = t if self._still_since is None else self._still_since
                if t - self._still_since >= self.still_time:
                    self._enter(self.ARMED)
            self._remember(sample)
            return None
        if self._state == self.ARMED:
            if not moving:
                self._remember(sample)
                return None
            self._enter(self.MOVING)
            self._still_since = None
            self._moved_from = self._window[0][0]
            self._buffer.clear()
            for old in self._context:
                self._buffer.append(*old)
            self._buffer.append(*sample)
            self._context.clear()
            return None
        # MOVING
        self._buffer.append(*sample)
        if moving:
            self._still_since = None
            return None
        if self._still_since is None:
            self._still_since = self._first_still = t
        if t - self._still_since < self.still_time:
            return None
        motion = self._buffer.samples(span=(self._moved_from, self._first_still))
        self._buffer.clear()
        self._enter(self.ARMED)
        self._still_since = None
        for k in range(len(motion)):            # the still tail is the next motion's context
            if motion.times[k] >= t - CONTEXT_S:
                self._remember((motion.times[k], motion.q[k],
                                None if motion.v is None else motion.v[k],
                                None if motion.tau is None else motion.tau[k],
                                motion.payloads[k] if motion.payloads else None))
        return motion
