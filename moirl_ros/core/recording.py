"""From a stream of joint samples to a demonstration on the optimal control time grid.

The steps, none of which knows about ROS (docs/recording.md says why each is as it is):

1. :class:`StampOrder` puts samples back in stamp order within a short window.
2. :class:`MotionSegmenter` cuts one motion out of a continuous stream: the expert's arm is
   still, moves, and is still again. Its speed is the slope of a local linear fit of the
   positions, and its threshold stays above the speed that the stream's own noise makes.
3. :func:`validate_samples` checks the recorded samples (finite values, matching shapes,
   enough of them, no gaps, stamps in order or, for the smoothing estimator, sortable).
4. :func:`steady_clock` puts the jittered stamps of a steady-rate source back on its clock,
   :func:`smooth_positions` fits a penalised quintic spline to the positions, its smoothing
   chosen per joint by generalised cross-validation (the noise the stream carries, stamp
   jitter included), and :func:`motion_span` cuts the motion where the smoothed speed
   crosses the threshold.
5. :func:`estimate_trajectory` puts it on knots 0..T at a constant dt: positions and
   velocities from the fit, joint torques from the measured efforts or by inverse dynamics
   (Pinocchio RNEA) of the fit, so positions, velocities and torques agree with the robot's
   dynamics. ``estimator='interpolate'`` keeps the exact cubic interpolation of clean streams.

The result is a :class:`moirl_ros.core.demo.Trajectory` with xs = [q, v] (T+1, 2 n) and
us = joint torques (T, n).
"""

from __future__ import annotations

import collections
import dataclasses
import heapq
import math
from typing import Any, Sequence

from moirl_ros.core.demo import MIN_KNOTS, Trajectory, validate_trajectory
from moirl_ros.core.errors import (InvalidDemonstrationError, InvalidJointStateError,
                                   InvalidOptionsError, RecordingInterruptedError)
import numpy as np
from scipy.interpolate import BSpline, CubicHermiteSpline, CubicSpline
from scipy.linalg import eigh, solve_triangular

#: Fewest raw samples a recording may have; a cubic spline needs 4 points to be a cubic.
MIN_SAMPLES = 4
#: Where torques of a demonstration come from.
EFFORT_SOURCES = ('auto', 'measured', 'rnea')
#: How positions and velocities are estimated from the samples (docs/recording.md).
ESTIMATORS = ('smoothing', 'interpolate')
#: Knot spacing (s) of the smoothing spline: it resolves motion up to ~10 Hz, and at 50 Hz
#: a knot interval still holds a sample (docs/recording.md#choice-by-measurement).
SMOOTHING_KNOT_SPACING = 0.02
#: Degree of the smoothing spline: quintic, so accelerations (for RNEA) are smooth.
SMOOTHING_DEGREE = 5
#: Order of the coefficient differences penalised (a P-spline penalty on the third
#: derivative, whose null space holds every quadratic motion).
SMOOTHING_PENALTY_ORDER = 3
#: GCV's degrees-of-freedom factor: 1.4 (Kim and Gu 2004, mgcv's gamma) keeps GCV from the
#: undersmoothing plain GCV (1.0) showed on jittered stamps
#: (docs/recording.md#choice-by-measurement).
GCV_GAMMA = 1.4
#: Smoothing parameters GCV chooses from (relative to the data's scale, see smooth_positions).
GCV_LAMBDAS = np.logspace(-16, 8, 49)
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


# =============================================================================================
# Recorded samples
# =============================================================================================


@dataclasses.dataclass(frozen=True)
class Samples:
    """Raw joint samples of one recording, joints in the robot's order.

    Attributes:
        times: (K,) sample times in s.
        q: (K, n) positions (rad).
        v: (K, n) measured velocities (rad/s), or None when not every sample carried them.
        tau: (K, n) measured efforts (Nm), or None when not every sample carried them.
        payloads: K opaque objects given with the samples (e.g. the raw messages, for a bag).
        span: (start, stop) in s of the motion inside the samples, as the segmenter saw it
            (the samples hold rest on both sides, for the estimator); None: all of them.
    """

    times: np.ndarray
    q: np.ndarray
    v: np.ndarray | None = None
    tau: np.ndarray | None = None
    payloads: tuple = ()
    span: tuple[float, float] | None = None

    def __len__(self) -> int:
        return int(self.times.shape[0])

    @property
    def duration(self) -> float:
        """Time from the first to the last sample, s (0 for fewer than 2 samples)."""
        return float(self.times[-1] - self.times[0]) if len(self) > 1 else 0.0


class SampleBuffer:
    """Samples appended one at a time while recording."""

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        """Forget every sample."""
        self._t: list[float] = []
        self._q: list[np.ndarray] = []
        self._v: list[np.ndarray | None] = []
        self._tau: list[np.ndarray | None] = []
        self._payloads: list[Any] = []

    def append(self, t: float, q: np.ndarray, v: np.ndarray | None = None,
               tau: np.ndarray | None = None, payload: Any = None) -> None:
        """Add one sample: time t (s), q (n,), optional v (n,) and tau (n,)."""
        self._t.append(float(t))
        self._q.append(np.asarray(q, dtype=float))
        self._v.append(None if v is None else np.asarray(v, dtype=float))
        self._tau.append(None if tau is None else np.asarray(tau, dtype=float))
        self._payloads.append(payload)

    def __len__(self) -> int:
        return len(self._t)

    @property
    def duration(self) -> float:
        """Time from the first to the last sample, s."""
        return self._t[-1] - self._t[0] if len(self._t) > 1 else 0.0

    def samples(self, stop: int | None = None, *,
                span: tuple[float, float] | None = None) -> Samples:
        """Return the first ``stop`` samples as arrays; all by default; ``span`` as Samples'.

        Velocities (efforts) are kept only if every one of these samples carried them: a
        spline through a mix of measured and missing values would be meaningless.
        """
        stop = len(self._t) if stop is None else stop

        def stacked(rows):
            rows = rows[:stop]
            if not rows or any(r is None for r in rows):
                return None
            return _stack(rows)

        return Samples(times=np.array(self._t[:stop], dtype=float),
                       q=_stack(self._q[:stop]) if stop else np.zeros((0, 0)),
                       v=stacked(self._v), tau=stacked(self._tau),
                       payloads=tuple(self._payloads[:stop]), span=span)


class StampOrder:
    """Puts samples back in stamp order within a window, for a stream whose stamps jitter.

    A fast source's stamps (1 kHz, 2 ms of jitter) arrive out of order; a sample is held
    until ``window`` of newer stamps has arrived, then released in order. A stamp equal to
    one already held or released is a repeat: dropped silently when its content is the same
    (a republished sample), rejected when it differs (two samples claim one time); one older
    than the last released is late beyond the window and rejected.

    Args:
        window: time (s) a sample is held, >= 0 (0 releases each sample at once, as a
            stream in order needs).
    """

    def __init__(self, window: float) -> None:
        if not (math.isfinite(window) and window >= 0):
            raise InvalidOptionsError(f'window must be >= 0, got {window!r}')
        self.window = float(window)
        self.clear()

    def clear(self) -> None:
        """Forget the held samples and the last released stamp."""
        self._held: list[tuple[float, int, Any, Any]] = []
        self._count = 0
        self._newest: float | None = None
        self.last_released: float | None = None
        self._last_content: Any = None

    def __len__(self) -> int:
        return len(self._held)

    def push(self, stamp: float, item: Any, *, content: Any = None
             ) -> list[tuple[float, Any]] | None:
        """Take one sample; returns the samples it releases, in order, or None for a repeat.

        Args:
            stamp: its time (s).
            item: what to release with it.
            content: what tells a repeat of the same sample (e.g. its positions' bytes)
                from another sample with the same stamp; None: every repeat is the same.

        Raises:
            InvalidJointStateError: the stamp is older than the last released one, or
                repeats one with other content.
        """
        if self.last_released is not None and stamp <= self.last_released:
            if stamp == self.last_released:
                return self._repeat(stamp, content, self._last_content)
            raise InvalidJointStateError(
                f'stamp {stamp:.6f} s goes back in time: the stream was at '
                f'{self.last_released:.6f} s, {self.last_released - stamp:.4f} s later '
                f'(more than the {self.window:g} s the recorder reorders)')
        for held in self._held:
            if stamp == held[0]:
                return self._repeat(stamp, content, held[3])
        heapq.heappush(self._held, (stamp, self._count, item, content))
        self._count += 1
        self._newest = stamp if self._newest is None else max(self._newest, stamp)
        return self._release(self._newest - self.window)

    def flush(self) -> list[tuple[float, Any]]:
        """Release every held sample, in order."""
        return self._release(math.inf)

    @staticmethod
    def _repeat(stamp: float, content: Any, earlier: Any) -> None:
        if content is not None and earlier is not None and content != earlier:
            raise InvalidJointStateError(
                f"stamp {stamp:.6f} s repeats an earlier sample's with other positions: two "
                'samples claim one time (the later one is dropped)')
        return None

    def _release(self, before: float) -> list[tuple[float, Any]]:
        out = []
        while self._held and self._held[0][0] <= before:
            stamp, _, item, self._last_content = heapq.heappop(self._held)
            out.append((stamp, item))
            self.last_released = stamp
        return out


def _stack(rows: Sequence[np.ndarray]) -> np.ndarray:
    """(K, n) of K rows; rows of different lengths are an error, not a ragged array."""
    sizes = {np.shape(r) for r in rows}
    if len(sizes) != 1:
        raise InvalidDemonstrationError(
            f'samples have different numbers of joints: {sorted(s[0] for s in sizes)}')
    return np.vstack(rows)


# =============================================================================================
# Motion segmentation
# =============================================================================================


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


# =============================================================================================
# Validation, resampling, velocities, torques
# =============================================================================================


def validate_samples(times, q, v=None, tau=None, *, min_samples: int = MIN_SAMPLES,
                     max_gap: float | None = None, sort: bool = False
                     ) -> tuple[np.ndarray, ...]:
    """Check raw samples of a recording and return them as float arrays.

    Args:
        times: (K,) sample times in s.
        q: (K, n) positions.
        v: (K, n) velocities, or None.
        tau: (K, n) efforts, or None.
        min_samples: fewest samples accepted (at least MIN_SAMPLES).
        max_gap: largest time (s) allowed between consecutive samples, or None for any.
        sort: put the samples in time order (stable) instead of requiring strictly
            increasing times: jittered stamps of a fast stream come out of order, and a
            smoothing fit takes repeated times.

    Returns:
        (times, q, v, tau) as float arrays (v, tau None when given None), in time order.

    Raises:
        InvalidDemonstrationError: naming the first problem found.
    """
    min_samples = max(int(min_samples), MIN_SAMPLES)
    times = np.asarray(times, dtype=float)
    q = np.asarray(q, dtype=float)
    if times.ndim != 1:
        raise InvalidDemonstrationError(f'times must be 1-D, got shape {times.shape}')
    k = times.shape[0]
    if k < min_samples:
        raise InvalidDemonstrationError(
            f'recording has {k} samples; at least {min_samples} are needed')
    if not np.isfinite(times).all():
        raise InvalidDemonstrationError('sample times hold NaN or infinite values')
    order = np.argsort(times, kind='stable') if sort else np.arange(k)
    times = times[order]
    steps = np.diff(times)
    if not sort and (steps <= 0.0).any():
        i = int(np.argmax(steps <= 0.0))
        raise InvalidDemonstrationError(
            f'sample times are not strictly increasing: sample {i + 1} at {times[i + 1]:.6f} s '
            f'follows {times[i]:.6f} s')
    if max_gap is not None and steps.max() > max_gap:
        i = int(np.argmax(steps))
        raise InvalidDemonstrationError(
            f'gap of {steps[i]:.3f} s between samples {i} and {i + 1} (max_gap {max_gap} s): '
            'samples were lost')
    if q.ndim != 2 or q.shape[0] != k or q.shape[1] == 0:
        raise InvalidDemonstrationError(
            f'positions must be ({k}, n) for {k} sample times, got shape {q.shape}')
    out = [times, q[order]]
    for name, arr in (('velocities', v), ('efforts', tau)):
        if arr is not None:
            arr = np.asarray(arr, dtype=float)
            if arr.shape != q.shape:
                raise InvalidDemonstrationError(
                    f'{name} have shape {arr.shape}, positions {q.shape}')
            arr = arr[order]
        out.append(arr)
    q = out[1]
    for name, arr in (('positions', q), ('velocities', out[2]), ('efforts', out[3])):
        if arr is not None and not np.isfinite(arr).all():
            row = int(np.argwhere(~np.isfinite(arr))[0][0])
            raise InvalidDemonstrationError(
                f'{name} hold NaN or infinite values (first at sample {row})')
    return tuple(out)


def knot_times(t0: float, t_end: float, dt: float) -> np.ndarray:
    """(T+1,) knots t0, t0 + dt, ..., the last one at or before t_end.

    Raises:
        InvalidDemonstrationError: fewer than MIN_KNOTS knots fit.
    """
    if not (math.isfinite(dt) and dt > 0.0):
        raise InvalidDemonstrationError(f'dt must be positive and finite, got {dt}')
    horizon = int(math.floor((t_end - t0) / dt + 1e-9))
    if horizon + 1 < MIN_KNOTS:
        raise InvalidDemonstrationError(
            f'recording lasts {t_end - t0:.4f} s: {horizon + 1} knots at dt={dt} s; at least '
            f'{MIN_KNOTS} are needed')
    return t0 + np.arange(horizon + 1) * dt


def zoh_interval_means(times: np.ndarray, values: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """Mean over each knot interval of a signal held constant from each sample to the next.

    Measured efforts are the torques applied until the next sample; the control of interval
    [t_k, t_k + dt) is their time average, which keeps the torque impulse of the interval.

    Args:
        times: (K,) sample times, increasing.
        values: (K, n) sample values.
        knots: (T+1,) knot times inside [times[0], times[-1]].

    Returns:
        (T, n) interval means.
    """
    # Integral of the held signal at the sample times; it is piecewise linear in between.
    area = np.vstack([np.zeros(values.shape[1]),
                      np.cumsum(values[:-1] * np.diff(times)[:, None], axis=0)])
    at_knots = np.column_stack([np.interp(knots, times, area[:, j])
                                for j in range(values.shape[1])])
    return np.diff(at_knots, axis=0) / np.diff(knots)[:, None]


def rnea_efforts(model, q: np.ndarray, v: np.ndarray, dt: float) -> np.ndarray:
    """Joint torques of each interval by inverse dynamics (Pinocchio RNEA).

    The acceleration of interval k is (v_{k+1} - v_k) / dt: with it, the Euler step of the
    optimal control problem's dynamics maps v_k exactly onto v_{k+1}.

    Args:
        model: pinocchio.Model with nq == nv == n.
        q: (T+1, n) positions at the knots.
        v: (T+1, n) velocities at the knots.
        dt: knot spacing in s.

    Returns:
        (T, n) torques tau_k = rnea(q_k, v_k, a_k).
    """
    import pinocchio as pin

    if model.nq != q.shape[1] or model.nv != q.shape[1]:
        raise InvalidDemonstrationError(
            f'robot model has nq={model.nq}, nv={model.nv}; the recording has {q.shape[1]} '
            'joints')
    data = model.createData()
    acc = np.diff(v, axis=0) / dt
    return np.vstack([pin.rnea(model, data, q[k], v[k], acc[k]).copy()
                      for k in range(acc.shape[0])])


#: Stamps are taken to come from a steady clock when they scatter about it by less than this
#: share of its period: then a stamp is put back on its clock tick with a chance of missing
#: it below 1e-4 (a 4-sigma round-off), docs/recording.md#what-the-recorder-does.
REGULAR_CLOCK_JITTER = 1.0 / 8.0


def steady_clock(times: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Put jittered stamps of a steady-rate source back on the ticks of its clock.

    A driver that stamps each sample when it arrives adds transport jitter to a sensor that
    samples at a steady rate; at a low rate that jitter is a large position error at speed
    (2 ms at 1 rad/s: 2 mrad). Each stamp is rounded to the nearest tick of the clock
    a + P k fitted to them by least squares (drops leave ticks empty); this is done only
    when the stamps scatter about the clock by less than REGULAR_CLOCK_JITTER of P and no
    two share a tick, else the stamps are not a steady clock's and None is returned.

    Args:
        times: (K,) sorted sample times (s).

    Returns:
        ((K,) the ticks, the period in s), or None.
    """
    steps = np.diff(times)
    steps = steps[steps > 0]
    if steps.size < 3:
        return None
    period = float(np.median(steps))
    origin = float(times[0])
    # Fitted on a prefix that doubles: a period a little off (the median step is biased by
    # drops) would misplace the far ticks of a long stream.
    n = 8
    while True:
        ticks = np.round((times[:n] - origin) / period)
        design = np.column_stack([np.ones_like(ticks), ticks])
        (origin, period), *_ = np.linalg.lstsq(design, times[:n], rcond=None)
        if not period > 0:
            return None
        if n >= times.size:
            break
        n = min(2 * n, times.size)
    ticks = np.round((times - origin) / period)
    scatter = times - (origin + period * ticks)
    spread = 1.4826 * float(np.median(np.abs(scatter)))
    if spread > REGULAR_CLOCK_JITTER * period or (np.diff(ticks) == 0).any():
        return None
    return origin + period * ticks, float(period)


@dataclasses.dataclass(frozen=True)
class SmoothedPositions:
    """A penalised spline fit of a recording's positions (:func:`smooth_positions`).

    Attributes:
        spline: scipy BSpline of t (s) with values (n,): the positions.
        velocity: its derivative.
        lam: (n,) smoothing parameter GCV chose per joint (relative to the data's scale).
        edf: (n,) effective degrees of freedom of each joint's fit.
        residual: (n,) standard deviation of the samples about the fit (rad): the noise the
            fit saw, stamp jitter included.
        t_range: (first, last) sample time (s).
    """

    spline: BSpline
    velocity: BSpline
    lam: np.ndarray
    edf: np.ndarray
    residual: np.ndarray
    t_range: tuple[float, float]


def smooth_positions(times: np.ndarray, q: np.ndarray, *,
                     knot_spacing: float = SMOOTHING_KNOT_SPACING,
                     gcv_gamma: float = GCV_GAMMA) -> SmoothedPositions:
    """Fit each joint's positions with a penalised quintic spline, smoothing chosen by GCV.

    A P-spline (Eilers and Marx 1996): B-splines of degree SMOOTHING_DEGREE on knots
    ``knot_spacing`` apart, coefficients c minimising ||q - B c||^2 / K + lam ||D c||^2
    with D the SMOOTHING_PENALTY_ORDER-th difference. lam is chosen per joint from
    GCV_LAMBDAS by generalised cross-validation, K rss / (K - gamma edf)^2, all of them at
    once through the Demmler-Reinsch basis (Ruppert, Wand and Carroll 2003, sec. 5.4). The
    smoothing thereby follows the noise the samples carry: sensor noise, and the position
    error v * e that a stamp late by e makes. Repeated and unordered times are fine.

    Args:
        times: (K,) sample times (s), finite.
        q: (K, n) positions.
        knot_spacing: spline knot spacing (s), > 0.
        gcv_gamma: GCV's factor on the degrees of freedom (1 is plain GCV).

    Returns:
        SmoothedPositions.
    """
    times = np.asarray(times, dtype=float)
    q = np.asarray(q, dtype=float)
    k = SMOOTHING_DEGREE
    t0, t1 = float(times.min()), float(times.max())
    segments = max(int(math.ceil((t1 - t0) / knot_spacing - 1e-9)), 1)
    h = max(t1 - t0, 1e-9) / segments
    knots = t0 + h * np.arange(-k, segments + k + 1)
    basis = BSpline.design_matrix(times, knots, k, extrapolate=True)
    m = basis.shape[1]
    n_samples = times.size
    gram = (basis.T @ basis).toarray() / n_samples
    gram += 1e-10 * np.trace(gram) / m * np.eye(m)       # a knot interval without samples
    penalty = np.diff(np.eye(m), n=SMOOTHING_PENALTY_ORDER, axis=0)
    chol = np.linalg.cholesky(gram)
    inv = solve_triangular(chol, np.eye(m), lower=True)
    s, u = eigh(inv @ (penalty.T @ penalty) @ inv.T)
    s = np.clip(s, 0.0, None)
    z = u.T @ (inv @ (basis.T @ q)) / n_samples          # (m, n) in the Demmler-Reinsch basis
    shrink = 1.0 / (1.0 + np.outer(GCV_LAMBDAS, s))      # (L, m)
    edf = shrink.sum(axis=1)                             # (L,)
    to_coeffs = inv.T @ u
    # ||q - B c||^2 / K = (the unpenalised fit's residual) + sum (1 - f)^2 z^2, for every
    # lambda and joint at once, without the cancellation of mean(q^2) - sum (2f - f^2) z^2.
    rss0 = np.mean((q - basis @ (to_coeffs @ z)) ** 2, axis=0)
    rss = rss0[None, :] + (1.0 - shrink) ** 2 @ (z * z)
    denom = 1.0 - gcv_gamma * edf / n_samples
    gcv = np.where(denom[:, None] > 0, rss / np.maximum(denom, 1e-12)[:, None] ** 2, np.inf)
    best = np.argmin(gcv, axis=0)                        # (n,)
    coeffs = to_coeffs @ (shrink[best].T * z)
    spline = BSpline(knots, coeffs, k, extrapolate=True)
    dof = edf[best]
    residual = np.sqrt(rss[best, np.arange(q.shape[1])] * n_samples
                       / np.maximum(n_samples - dof, 1.0))
    return SmoothedPositions(spline=spline, velocity=spline.derivative(),
                             lam=GCV_LAMBDAS[best], edf=dof, residual=residual,
                             t_range=(t0, t1))


def motion_span(fit: SmoothedPositions, threshold: float, *,
                within: tuple[float, float] | None = None, resolution: float = 1e-3
                ) -> tuple[float, float]:
    """Return the motion's ends in a fit: where the smoothed speed crosses ``threshold``.

    From the last time before the motion to the first time after it that the smoothed
    speed (the largest joint speed) is at or below the threshold. The motion is every
    stretch above the threshold that overlaps ``within`` (the segmenter's span, which holds
    any pause shorter than still_time); a stretch outside it is the fit's wobble at the
    recording's ends, not motion.

    Args:
        fit: the smoothed positions of a recording.
        threshold: speed (rad/s) above which the arm moves.
        within: (start, stop) in s the motion overlaps; None: the whole fit.
        resolution: time step (s) of the search.

    Returns:
        (start, stop) in s, inside fit.t_range.

    Raises:
        InvalidDemonstrationError: the smoothed speed never exceeds the threshold (the
            motion was noise), or the motion reaches the first or last sample.
    """
    t0, t1 = fit.t_range
    grid = np.linspace(t0, t1, max(int(round((t1 - t0) / resolution)), 1) + 1)
    moving = np.abs(fit.velocity(grid)).max(axis=1) > threshold
    # Stretches [a, b) of consecutive moving grid points.
    edges = np.flatnonzero(np.diff(np.r_[0, moving.astype(np.int8), 0]))
    runs = list(zip(edges[::2], edges[1::2]))
    if within is not None:
        runs = [(a, b) for a, b in runs if grid[a] <= within[1] and grid[b - 1] >= within[0]]
    if not runs:
        speed = np.abs(fit.velocity(grid)).max()
        raise InvalidDemonstrationError(
            f'no motion: the smoothed speed stays below {threshold:g} rad/s (at most '
            f'{speed:.3g} rad/s); what looked like motion was noise')
    first, last = runs[0][0], runs[-1][1] - 1
    if first == 0 or last == grid.size - 1:
        end = 'first' if first == 0 else 'last'
        raise InvalidDemonstrationError(
            f'the arm moves at the {end} sample (smoothed speed above {threshold:g} rad/s): '
            'the recording does not hold the rest on both sides of the motion')
    return float(grid[first - 1]), float(grid[last + 1])


@dataclasses.dataclass(frozen=True)
class Estimate:
    """A demonstration estimated from samples (:func:`estimate_trajectory`).

    Attributes:
        trajectory: the Trajectory on knots start + k dt.
        start: time (s, the samples' clock) of knot 0.
        fit: the smoothing fit, or None for the interpolating estimator.
    """

    trajectory: Trajectory
    start: float
    fit: SmoothedPositions | None


def samples_to_trajectory(times, q, v=None, tau=None, **options) -> Trajectory:
    """Return :func:`estimate_trajectory`'s trajectory (same arguments)."""
    return estimate_trajectory(times, q, v, tau, **options).trajectory


def estimate_trajectory(times, q, v=None, tau=None, *, dt: float, model=None,
                        effort_source: str = 'auto', min_samples: int = MIN_SAMPLES,
                        max_gap: float | None = None, estimator: str = 'smoothing',
                        span: tuple[float, float] | None = None,
                        motion_threshold: float | None = None,
                        knot_spacing: float = SMOOTHING_KNOT_SPACING,
                        gcv_gamma: float = GCV_GAMMA, steady: bool = True) -> Estimate:
    """Validate raw samples and turn them into a Trajectory on knots t0 + k dt, k = 0..T.

    With ``estimator='smoothing'`` (the default) positions are a penalised spline fit of the
    positions (:func:`smooth_positions`), velocities its derivative: both consistent, and
    robust to noise, stamp jitter, drops, repeated and unordered stamps. Measured velocities
    are not used (a driver's are filtered differences with their own delay and noise). With
    ``motion_threshold``, the knots cover :func:`motion_span` of the fit inside ``span``'s
    place (the samples' rest on both sides is context for the fit, not motion).

    With ``estimator='interpolate'`` positions are interpolated by a cubic spline (Hermite
    through the measured velocities when there are any, else not-a-knot through the
    positions alone), so a cubic motion is reproduced exactly: for clean, exactly stamped
    streams (a simulator's). Velocities are the spline of the measured ones, or the
    derivative of the position spline; times must be strictly increasing.

    Torques are the interval means of the measured efforts, or RNEA of the knots.

    Args:
        times: (K,) sample times in s.
        q: (K, n) positions (rad), joints in the model's order.
        v: (K, n) measured velocities, or None.
        tau: (K, n) measured efforts, or None to use inverse dynamics.
        dt: knot spacing of the result in s.
        model: pinocchio.Model of the robot (nq == nv == n); needed for RNEA.
        effort_source: 'auto' (measured if given, else RNEA), 'measured' (tau required) or
            'rnea' (ignore tau).
        min_samples: fewest samples accepted.
        max_gap: largest time (s) allowed between samples, or None.
        estimator: one of ESTIMATORS.
        span: (start, stop) of the motion as the segmenter saw it (Samples.span), or None.
        motion_threshold: speed (rad/s) that :func:`motion_span` cuts the motion at
            (smoothing only); None: the knots cover ``span``, or all samples.
        knot_spacing, gcv_gamma: as :func:`smooth_positions`'.
        steady: put the stamps on the ticks of a steady clock first where they are those of
            one (:func:`steady_clock`; smoothing only).

    Returns:
        Estimate: the Trajectory with xs (T+1, 2n) = [q, v] and us (T, n), dt; the time of
        its knot 0.

    Raises:
        InvalidDemonstrationError: naming the problem with the samples.
        InvalidOptionsError: an unknown effort_source or estimator, or RNEA without a model.
    """
    if effort_source not in EFFORT_SOURCES:
        raise InvalidOptionsError(
            f'effort_source must be one of {EFFORT_SOURCES}, got {effort_source!r}')
    if estimator not in ESTIMATORS:
        raise InvalidOptionsError(f'estimator must be one of {ESTIMATORS}, got {estimator!r}')
    smoothing = estimator == 'smoothing'
    times, q, v, tau = validate_samples(times, q, v, tau, min_samples=min_samples,
                                        max_gap=max_gap, sort=smoothing)
    start, stop = (times[0], times[-1]) if span is None else span
    fit = None
    if smoothing:
        clock = steady_clock(times) if steady else None
        fit = smooth_positions(times if clock is None else clock[0], q,
                               knot_spacing=knot_spacing, gcv_gamma=gcv_gamma)
        if motion_threshold is not None:
            start, stop = motion_span(fit, motion_threshold, within=span)
            inside = int(np.count_nonzero((times >= start) & (times <= stop)))
            if inside < min_samples:
                raise InvalidDemonstrationError(
                    f'the motion ({stop - start:.3f} s) holds {inside} samples; at least '
                    f'{max(int(min_samples), MIN_SAMPLES)} are needed')
        knots = knot_times(start, stop, dt)
        q_knots, v_knots = fit.spline(knots), fit.velocity(knots)
    else:
        knots = knot_times(start, stop, dt)
        if v is not None:
            q_spline = CubicHermiteSpline(times, q, v, axis=0)
            v_knots = CubicSpline(times, v, axis=0)(knots)
        else:
            q_spline = CubicSpline(times, q, axis=0)
            v_knots = q_spline.derivative()(knots)
        q_knots = q_spline(knots)
    if effort_source == 'measured' and tau is None:
        raise InvalidDemonstrationError(
            "effort_source is 'measured' but the samples carry no efforts")
    if tau is not None and effort_source != 'rnea':
        us = zoh_interval_means(times, tau, knots)
    else:
        if model is None:
            raise InvalidOptionsError('efforts are missing and no robot model was given for RNEA')
        us = rnea_efforts(model, q_knots, v_knots, dt)
    traj = Trajectory(xs=np.hstack([q_knots, v_knots]), us=us, dt=dt)
    traj = validate_trajectory(traj, nx=2 * q.shape[1], nu=q.shape[1], dt=dt)
    return Estimate(trajectory=traj, start=float(knots[0]), fit=fit)


# =============================================================================================
# What a stream carries (moirl take-info)
# =============================================================================================


@dataclasses.dataclass(frozen=True)
class StreamStatistics:
    """Rate, stamp jitter, losses and noise of a JointState stream, as the recorder sees it.

    Attributes:
        samples: messages with positions of the robot's joints.
        duration: first to last stamp (s).
        rate_hz: the source's rate, of its steady clock (:func:`steady_clock`), where the
            stamps are a steady clock's; else the rate received.
        jitter_s: standard deviation of a stamp about the steady clock (robust: from the
            median absolute deviation of the steps, which holds sqrt(2) of it).
        dropped: samples the steady clock has and the stream lacks; None where the stamps
            are no steady clock's (then drops cannot be told from jitter).
        repeated: stamps equal to the one before.
        out_of_order: stamps older than the one before.
        gaps: steps longer than max_gap.
        position_noise: (n,) :func:`position_noise` of the samples (rad).
        noise_floor: speed (rad/s) that noise makes in the segmenter's fit of speed_window.
        threshold: the segmenter's threshold for this noise (rad/s).
    """

    samples: int
    duration: float
    rate_hz: float
    jitter_s: float
    dropped: int | None
    repeated: int
    out_of_order: int
    gaps: int
    position_noise: np.ndarray
    noise_floor: float
    threshold: float


def stream_statistics(stamps: np.ndarray, q: np.ndarray, *, velocity_threshold: float,
                      speed_window: float = SPEED_WINDOW_S,
                      max_gap: float | None = None) -> StreamStatistics:
    """Describe a stream: rate, jitter, losses, noise and the threshold the segmenter uses.

    Args:
        stamps: (K,) stamps (s) in arrival order.
        q: (K, n) positions, the robot's joints.
        velocity_threshold: the segmenter's parameter (rad/s).
        speed_window: the segmenter's speed fit length (s).
        max_gap: steps longer than this (s) are counted as gaps; None: none.

    Returns:
        StreamStatistics.
    """
    stamps = np.asarray(stamps, dtype=float)
    q = np.asarray(q, dtype=float)
    steps = np.diff(stamps)
    # In arrival order a step is the period plus the difference of two jitters, whatever
    # their size: its median is the period, its spread sqrt(2) jitters (drops are few).
    moved = steps[steps != 0]
    unique = np.unique(stamps)
    clock = steady_clock(unique) if stamps.size else None
    period = float(np.median(moved)) if moved.size else math.nan
    ok = moved.size and period > 0
    jitter = (1.4826 * float(np.median(np.abs(moved - period))) / math.sqrt(2.0)) if ok else 0.0
    duration = float(stamps.max() - stamps.min()) if stamps.size else 0.0
    dropped = None
    if clock is not None:
        period = clock[1]
        dropped = max(int(round(duration / period)) + 1 - unique.size, 0)
    elif ok and duration > 0:
        # Jitter beyond an eighth of a period hides which ticks are empty: the rate is the
        # one received, drops included.
        period = duration / (unique.size - 1)
    noise = position_noise(q)
    # The noise floor of a fit over speed_window of samples at this rate.
    n_fit = (max(SPEED_WINDOW_MIN_SAMPLES, int(round(speed_window / period)) + 1) if ok
             else SPEED_WINDOW_MIN_SAMPLES)
    offsets = (np.arange(n_fit) - (n_fit - 1) / 2.0) * (period if ok else 0.0)
    stt = float(offsets @ offsets)
    floor = float(noise.max()) / math.sqrt(stt) if stt > 0 and noise.size else 0.0
    ordered = np.diff(np.sort(stamps))
    return StreamStatistics(
        samples=int(stamps.size), duration=duration, rate_hz=1.0 / period if ok else 0.0,
        jitter_s=jitter, dropped=dropped, repeated=int(np.sum(steps == 0)),
        out_of_order=int(np.sum(steps < 0)),
        gaps=int(np.sum(ordered > max_gap)) if max_gap is not None else 0,
        position_noise=noise, noise_floor=floor,
        threshold=max(float(velocity_threshold), NOISE_FLOOR_FACTOR * floor))
