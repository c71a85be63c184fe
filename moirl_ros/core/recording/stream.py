"""What a JointState stream carries: rate, jitter, losses, noise (moirl take-info)."""

from __future__ import annotations

import dataclasses
import math

from moirl_ros.core.recording.segmenter import (NOISE_FLOOR_FACTOR, position_noise,
                                                SPEED_WINDOW_MIN_SAMPLES, SPEED_WINDOW_S)
from moirl_ros.core.recording.smoothing import steady_clock
import numpy as np

__all__ = ['StreamStatistics', 'stream_statistics']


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
