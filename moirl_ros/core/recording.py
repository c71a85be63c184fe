"""From a stream of joint samples to a demonstration on the optimal control time grid.

Three steps, none of which knows about ROS:

1. :class:`MotionSegmenter` cuts one motion out of a continuous stream: the expert's arm is
   still, moves, and is still again.
2. :func:`validate_samples` checks the recorded samples (monotonic stamps, finite values,
   matching shapes, enough of them, no gaps).
3. :func:`samples_to_trajectory` resamples them onto knots 0..T at a constant dt and fills
   what the stream did not carry: velocities by differentiating a cubic spline of the
   positions, joint torques by inverse dynamics (Pinocchio RNEA).

The result is a :class:`moirl_ros.core.demo.Trajectory` with xs = [q, v] (T+1, 2 n) and
us = joint torques (T, n).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Sequence

from moirl_ros.core.demo import MIN_KNOTS, Trajectory, validate_trajectory
from moirl_ros.core.errors import (InvalidDemonstrationError, InvalidOptionsError,
                                   RecordingInterruptedError)
import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline

#: Fewest raw samples a recording may have; a cubic spline needs 4 points to be a cubic.
MIN_SAMPLES = 4
#: Where torques of a demonstration come from.
EFFORT_SOURCES = ('auto', 'measured', 'rnea')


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
    """

    times: np.ndarray
    q: np.ndarray
    v: np.ndarray | None = None
    tau: np.ndarray | None = None
    payloads: tuple = ()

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

    def samples(self, stop: int | None = None) -> Samples:
        """Return the first ``stop`` samples as arrays; all by default.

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
                       payloads=tuple(self._payloads[:stop]))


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


class MotionSegmenter:
    """Finds the start and the stop of a motion in a stream of joint samples.

    The arm must first be still for ``still_time`` (so a recorder started while the arm is
    moving never records half a motion). A motion starts at the first sample whose speed
    (the largest joint speed) exceeds ``velocity_threshold``; the recording starts one sample
    earlier, at the last still one, so the demonstration begins at rest. The motion stops
    once the speed has stayed at or below the threshold for ``still_time``; the recording
    ends at the first of those still samples (the still tail is not part of the motion).
    The segmenter then re-arms at once: the tail was still long enough.

    Speeds come from measured velocities when a sample has them, else from the finite
    difference to the previous sample.

    With ``max_gap``, a stream that breaks for longer (a source restarted, a lost link) ends
    what it interrupts: a motion in progress is dropped, and a motion already under way in
    the first sample after the gap (its start was never seen) is not recorded; either way
    update() raises RecordingInterruptedError and the arm must be still for still_time again.
    A gap while the arm is still changes nothing: the next still sample is the rest start.

    Args:
        velocity_threshold: speed (rad/s) above which the arm moves, > 0.
        still_time: time (s) the arm must stay still to end (and arm) a motion, > 0.
        max_gap: largest time (s) between samples of a motion, > 0; None: no check (the
            recording's validation still rejects a motion with a gap).
    """

    SETTLING = 'settling'  #: waiting for the arm to be still for still_time
    ARMED = 'armed'  #: still; the next moving sample starts a recording
    MOVING = 'moving'  #: recording

    def __init__(self, *, velocity_threshold: float, still_time: float,
                 max_gap: float | None = None) -> None:
        checked = [('velocity_threshold', velocity_threshold), ('still_time', still_time)]
        if max_gap is not None:
            checked.append(('max_gap', max_gap))
        for name, value in checked:
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InvalidOptionsError(f'{name} must be a positive number, got {value!r}')
        self.velocity_threshold = float(velocity_threshold)
        self.still_time = float(still_time)
        self.max_gap = None if max_gap is None else float(max_gap)
        self._buffer = SampleBuffer()
        self._prev: tuple[float, np.ndarray] | None = None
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

    def abort(self) -> None:
        """Drop any recording in progress; wait for the arm to be still again before arming."""
        self._state = self.SETTLING
        self._still_since: float | None = None
        self._first_still = -1
        self._buffer.clear()
        self._pre_roll: tuple | None = None
        self._unseen_gap: float | None = None   # gap before the last sample, speed unknown

    def _interrupt(self, sample: tuple, moving: bool, gap: float, where: str) -> None:
        """Wait for stillness again from ``sample`` on, and raise RecordingInterruptedError."""
        self.abort()
        self._still_since = None if moving else float(sample[0])
        self._pre_roll = sample
        raise RecordingInterruptedError(
            f'no joint state for {gap:.3f} s (more than max_gap {self.max_gap:g} s) {where}; '
            f'the arm must be still for {self.still_time:g} s before the next recording')

    def speed(self, t: float, q: np.ndarray, v: np.ndarray | None = None) -> float:
        """Largest joint speed of a sample (rad/s): from v, or the difference to the previous."""
        if v is not None:
            return float(np.max(np.abs(v))) if np.size(v) else 0.0
        if self._prev is None or t <= self._prev[0]:
            return 0.0
        return float(np.max(np.abs(q - self._prev[1]))) / (t - self._prev[0])

    def update(self, t: float, q: np.ndarray, v: np.ndarray | None = None,
               tau: np.ndarray | None = None, payload: Any = None) -> Samples | None:
        """Feed one sample; returns the recorded motion when this sample completes one.

        Args:
            t: sample time (s), increasing from call to call.
            q: (n,) positions.
            v: (n,) measured velocities, or None.
            tau: (n,) measured efforts, or None.
            payload: anything to carry along (returned in Samples.payloads).

        Returns:
            The motion's samples (from the last still sample before it to the first still
            sample after it), or None.

        Raises:
            RecordingInterruptedError: with max_gap, this sample came after a gap that broke
                a motion (see the class); the sample is taken, as the first of a new wait
                for the arm to be still.
        """
        q = np.asarray(q, dtype=float)
        gap = t - self._prev[0] if self._prev is not None else 0.0
        broke = self.max_gap is not None and gap > self.max_gap
        if broke:
            self._prev = None               # no finite-difference speed across the gap
        moving = self.speed(t, q, v) > self.velocity_threshold
        self._prev = (float(t), q)
        sample = (t, q, v, tau, payload)
        # Without measured velocities the first sample after a gap has no speed: the next
        # one tells whether the arm was already moving when the stream resumed.
        after_gap, self._unseen_gap = self._unseen_gap, (gap if broke and v is None else None)
        if broke and self._state == self.MOVING:
            self._interrupt(sample, moving, gap, 'in the middle of a motion: the motion is '
                            'dropped')
        if self._state == self.ARMED and moving and (broke or after_gap is not None):
            self._interrupt(sample, moving, gap if broke else after_gap,
                            'and the arm was moving when they resumed: that motion is not '
                            'recorded (its start was not seen)')
        if self._state == self.SETTLING:
            if moving:
                self._still_since = None
            else:
                self._still_since = t if self._still_since is None else self._still_since
                if t - self._still_since >= self.still_time:
                    self._state = self.ARMED
            self._pre_roll = sample
            return None
        if self._state == self.ARMED:
            if moving:
                self._state = self.MOVING
                self._still_since = None
                self._buffer.clear()
                if self._pre_roll is not None:
                    self._buffer.append(*self._pre_roll)
                self._buffer.append(*sample)
            else:
                self._pre_roll = sample
            return None
        # MOVING
        self._buffer.append(*sample)
        if moving:
            self._still_since = None
            return None
        if self._still_since is None:
            self._still_since = t
            self._first_still = len(self._buffer)
        if t - self._still_since < self.still_time:
            return None
        motion = self._buffer.samples(stop=self._first_still)
        self._buffer.clear()
        self._state = self.ARMED
        self._still_since = None
        self._pre_roll = sample
        return motion


# =============================================================================================
# Validation, resampling, velocities, torques
# =============================================================================================


def validate_samples(times, q, v=None, tau=None, *, min_samples: int = MIN_SAMPLES,
                     max_gap: float | None = None) -> tuple[np.ndarray, ...]:
    """Check raw samples of a recording and return them as float arrays.

    Args:
        times: (K,) sample times in s.
        q: (K, n) positions.
        v: (K, n) velocities, or None.
        tau: (K, n) efforts, or None.
        min_samples: fewest samples accepted (at least MIN_SAMPLES).
        max_gap: largest time (s) allowed between consecutive samples, or None for any.

    Returns:
        (times, q, v, tau) as float arrays (v, tau None when given None).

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
    steps = np.diff(times)
    if (steps <= 0.0).any():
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
    out = [times, q]
    for name, arr in (('velocities', v), ('efforts', tau)):
        if arr is not None:
            arr = np.asarray(arr, dtype=float)
            if arr.shape != q.shape:
                raise InvalidDemonstrationError(
                    f'{name} have shape {arr.shape}, positions {q.shape}')
        out.append(arr)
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


def samples_to_trajectory(times, q, v=None, tau=None, *, dt: float, model=None,
                          effort_source: str = 'auto', min_samples: int = MIN_SAMPLES,
                          max_gap: float | None = None) -> Trajectory:
    """Validate raw samples and turn them into a Trajectory on knots t0 + k dt, k = 0..T.

    Positions are interpolated by a cubic spline (Hermite through the measured velocities
    when there are any, else not-a-knot through the positions alone), so a cubic motion is
    reproduced exactly. Velocities are the spline of the measured ones, or the derivative of
    the position spline. Torques are the interval means of the measured efforts, or RNEA.

    Args:
        times: (K,) sample times in s, strictly increasing.
        q: (K, n) positions (rad), joints in the model's order.
        v: (K, n) measured velocities, or None to differentiate.
        tau: (K, n) measured efforts, or None to use inverse dynamics.
        dt: knot spacing of the result in s.
        model: pinocchio.Model of the robot (nq == nv == n); needed for RNEA.
        effort_source: 'auto' (measured if given, else RNEA), 'measured' (tau required) or
            'rnea' (ignore tau).
        min_samples: fewest samples accepted.
        max_gap: largest time (s) allowed between samples, or None.

    Returns:
        Trajectory with xs (T+1, 2n) = [q, v] and us (T, n), dt.

    Raises:
        InvalidDemonstrationError: naming the problem with the samples.
        InvalidOptionsError: an unknown effort_source, or RNEA without a model.
    """
    if effort_source not in EFFORT_SOURCES:
        raise InvalidOptionsError(
            f'effort_source must be one of {EFFORT_SOURCES}, got {effort_source!r}')
    times, q, v, tau = validate_samples(times, q, v, tau, min_samples=min_samples,
                                        max_gap=max_gap)
    knots = knot_times(times[0], times[-1], dt)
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
    return validate_trajectory(traj, nx=2 * q.shape[1], nu=q.shape[1], dt=dt)
