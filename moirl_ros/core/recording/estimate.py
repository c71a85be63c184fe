"""From validated samples to a Trajectory on the optimal control grid."""

from __future__ import annotations

import dataclasses
import math

from moirl_ros.core.demo import MIN_KNOTS, Trajectory, validate_trajectory
from moirl_ros.core.errors import InvalidDemonstrationError, InvalidOptionsError
from moirl_ros.core.recording.samples import MIN_SAMPLES, validate_samples
from moirl_ros.core.recording.smoothing import (GCV_GAMMA, motion_span, smooth_positions,
                                                SmoothedPositions, SMOOTHING_KNOT_SPACING,
                                                steady_clock)
import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline

__all__ = ['EFFORT_SOURCES', 'ESTIMATORS', 'Estimate', 'estimate_trajectory', 'knot_times',
           'rnea_efforts', 'samples_to_trajectory', 'zoh_interval_means']


#: Where torques of a demonstration come from.
EFFORT_SOURCES = ('auto', 'measured', 'rnea')
#: How positions and velocities are estimated from the samples (docs/recording.md).
ESTIMATORS = ('smoothing', 'interpolate')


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
                        motion_threshold: float | None = None, open_ends: bool = False,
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
        open_ends: as :func:`motion_span`'s: a motion may reach the first or last sample.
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
            start, stop = motion_span(fit, motion_threshold, within=span, open_ends=open_ends)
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
