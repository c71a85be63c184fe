"""Positions from noisy, jittered samples: the steady clock, the P-spline, the cut."""

from __future__ import annotations

import dataclasses
import math

from moirl_ros.core.errors import InvalidDemonstrationError
import numpy as np
from scipy.interpolate import BSpline
from scipy.linalg import eigh, solve_triangular

__all__ = ['GCV_GAMMA', 'GCV_LAMBDAS', 'REGULAR_CLOCK_JITTER', 'SMOOTHING_DEGREE',
           'SMOOTHING_KNOT_SPACING', 'SMOOTHING_PENALTY_ORDER', 'SmoothedPositions',
           'motion_span', 'smooth_positions', 'steady_clock']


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
                within: tuple[float, float] | None = None, resolution: float = 1e-3,
                open_ends: bool = False) -> tuple[float, float]:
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
        open_ends: a motion that reaches the first or last sample ends there (a take
            recorded between ~/start and ~/stop: a correction starts in motion); else that is
            an error.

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
    if open_ends:
        return float(grid[max(first - 1, 0)]), float(grid[min(last + 1, grid.size - 1)])
    if first == 0 or last == grid.size - 1:
        end = 'first' if first == 0 else 'last'
        raise InvalidDemonstrationError(
            f'the arm moves at the {end} sample (smoothed speed above {threshold:g} rad/s): '
            'the recording does not hold the rest on both sides of the motion')
    return float(grid[first - 1]), float(grid[last + 1])
