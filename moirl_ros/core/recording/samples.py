"""Recorded samples: the buffer, the stamp order, their validation."""

from __future__ import annotations

import dataclasses
import heapq
import math
from typing import Any, Sequence

from moirl_ros.core.errors import (InvalidDemonstrationError, InvalidJointStateError,
                                   InvalidOptionsError)
import numpy as np

__all__ = ['MIN_SAMPLES', 'Samples', 'SampleBuffer', 'StampOrder', 'validate_samples']


#: Fewest raw samples a recording may have; a cubic spline needs 4 points to be a cubic.
MIN_SAMPLES = 4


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
