"""Demonstrations: a time-discretised trajectory, its validation, resampling and velocities.

A demonstration is what the learner sees of the expert: states and controls at the knots of
a uniform time grid. Nothing here knows about cost weights.
"""

from __future__ import annotations

import dataclasses

from moirl_ros.core.errors import InvalidDemonstrationError
import numpy as np

#: Relative tolerance on dt when a demonstration is checked against a problem's time step.
DT_RTOL = 1e-6
#: Fewest knots (states) a demonstration may have: x_0, x_1, x_2.
MIN_KNOTS = 3
#: Default fewest knots of a demonstration learned from (irl_node, moirl learn --bag).
DEFAULT_MIN_KNOTS = 10
#: Default cap on a learned demonstration's knots (100 s at dt 0.01): its problem is kept
#: while learning, about 0.34 MB a knot on the Kuka, so a recording of minutes would take
#: gigabytes.
MAX_KNOTS = 10000


def _frozen_array(value, *, name: str, ndim: int) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)  # a copy: the trajectory owns its data
    except (TypeError, ValueError) as exc:
        raise InvalidDemonstrationError(f'{name} is not a numeric array: {exc}') from exc
    if arr.ndim == 1 and ndim == 2:
        arr = arr[:, None]
    if arr.ndim != ndim:
        raise InvalidDemonstrationError(f'{name} must be {ndim}-D, got shape {arr.shape}')
    arr.setflags(write=False)
    return arr


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """States and controls on a uniform time grid.

    Attributes:
        xs: (T+1, nx) states x_0..x_T.
        us: (T, nu) controls u_0..u_{T-1}.
        dt: knot spacing in s.
    """

    xs: np.ndarray
    us: np.ndarray
    dt: float

    def __post_init__(self):
        object.__setattr__(self, 'xs', _frozen_array(self.xs, name='xs', ndim=2))
        object.__setattr__(self, 'us', _frozen_array(self.us, name='us', ndim=2))
        try:
            dt = float(self.dt)
        except (TypeError, ValueError) as exc:
            raise InvalidDemonstrationError(f'dt is not a number: {self.dt!r}') from exc
        object.__setattr__(self, 'dt', dt)

    @property
    def horizon(self) -> int:
        """T, the number of control intervals."""
        return self.us.shape[0]

    @property
    def nx(self) -> int:
        return self.xs.shape[1]

    @property
    def nu(self) -> int:
        return self.us.shape[1]

    @property
    def times(self) -> np.ndarray:
        """(T+1,) knot times in s, starting at 0."""
        return np.arange(self.xs.shape[0]) * self.dt


def validate_trajectory(traj: Trajectory, *, nx: int | None = None, nu: int | None = None,
                        dt: float | None = None, horizon: int | None = None) -> Trajectory:
    """Check a demonstration against what a problem expects.

    Args:
        traj: the trajectory to check.
        nx: expected state dimension, or None to skip.
        nu: expected control dimension, or None to skip.
        dt: expected time step in s (relative tolerance DT_RTOL), or None to skip.
        horizon: expected T, or None to skip.

    Returns:
        traj itself, so calls can be chained.

    Raises:
        InvalidDemonstrationError: naming the first problem found.
    """
    if not isinstance(traj, Trajectory):
        raise InvalidDemonstrationError(f'expected a Trajectory, got {type(traj).__name__}')
    n_knots = traj.xs.shape[0]
    if n_knots < MIN_KNOTS:
        raise InvalidDemonstrationError(
            f'demonstration has {n_knots} knots; at least {MIN_KNOTS} are needed')
    if traj.us.shape[0] != n_knots - 1:
        raise InvalidDemonstrationError(
            f'us has {traj.us.shape[0]} rows; with {n_knots} states it needs {n_knots - 1}')
    for name, arr in (('xs', traj.xs), ('us', traj.us)):
        bad = ~np.isfinite(arr)
        if bad.any():
            row = int(np.argwhere(bad)[0][0])
            raise InvalidDemonstrationError(
                f'{name} holds {int(bad.sum())} NaN or infinite values (first at knot {row})')
    if not np.isfinite(traj.dt) or traj.dt <= 0.0:
        raise InvalidDemonstrationError(f'dt must be positive and finite, got {traj.dt}')
    if nx is not None and traj.nx != nx:
        raise InvalidDemonstrationError(f'state dimension is {traj.nx}, expected nx={nx}')
    if nu is not None and traj.nu != nu:
        raise InvalidDemonstrationError(f'control dimension is {traj.nu}, expected nu={nu}')
    if dt is not None and abs(traj.dt - dt) > DT_RTOL * abs(dt):
        raise InvalidDemonstrationError(
            f'dt is {traj.dt} s but the problem uses dt={dt} s; resample the demonstration')
    if horizon is not None and traj.horizon != horizon:
        raise InvalidDemonstrationError(
            f'demonstration has T={traj.horizon} intervals, the problem has T={horizon}')
    return traj


def resample(traj: Trajectory, dt: float, *, duration: float | None = None) -> Trajectory:
    """Linear interpolation of states and zero-order hold of controls onto a new time step.

    Args:
        traj: source trajectory (validated first).
        dt: new time step in s.
        duration: length in s of the result; defaults to the largest multiple of dt that fits.

    Returns:
        A trajectory with knots at 0, dt, 2 dt, ...
    """
    validate_trajectory(traj)
    if not np.isfinite(dt) or dt <= 0.0:
        raise InvalidDemonstrationError(f'resampling dt must be positive, got {dt}')
    t_end = traj.times[-1]
    if duration is None:
        duration = t_end
    n = int(np.floor(duration / dt + 1e-9))
    if n < MIN_KNOTS - 1:
        raise InvalidDemonstrationError(
            f'{duration} s at dt={dt} s gives {n + 1} knots; at least {MIN_KNOTS} are needed')
    t_new = np.arange(n + 1) * dt
    t_new = np.minimum(t_new, t_end)
    xs = np.column_stack([np.interp(t_new, traj.times, traj.xs[:, j]) for j in range(traj.nx)])
    idx = np.minimum(np.floor(t_new[:-1] / traj.dt + 1e-9).astype(int), traj.horizon - 1)
    return Trajectory(xs=xs, us=traj.us[idx], dt=dt)


def velocity_from_positions(q: np.ndarray, dt: float) -> np.ndarray:
    """Velocities by finite differences (central inside, one-sided at the ends).

    Args:
        q: (K, nq) positions at uniform spacing dt, K >= 2.
        dt: spacing in s.

    Returns:
        (K, nq) velocities.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[0] < 2:
        raise InvalidDemonstrationError(f'positions must be (K >= 2, nq), got {q.shape}')
    if not np.isfinite(q).all():
        raise InvalidDemonstrationError('positions hold NaN or infinite values')
    return np.gradient(q, dt, axis=0)
