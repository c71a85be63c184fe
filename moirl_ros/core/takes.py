"""Takes with exact ground truth: smooth arm motions and the JointState streams they make.

A take is what a person or a robot driver produces: the arm at rest, a smooth motion, the
arm at rest again, sampled by a sensor at some rate with stamp jitter, encoder noise, lost
and repeated samples, extra joints and names in any order. This module makes such takes
with their exact ground truth, without ROS, so that an estimate of the motion (the
recorder's demonstration) can be compared with the motion itself.

The motion (:class:`GroundTruth`) is a path Q(u) in joint space traversed with a time
scaling s(t): q(t) = Q(s(t)), v = Q'(s) s', a = Q''(s) s'^2 + Q'(s) s''. The time scaling
is minimum-jerk blending of a monotone warp, so s' and s'' vanish at t = 0 and at the
duration D: the motion leaves rest and comes back to rest with positions, velocities and
accelerations continuous (C2) at both junctions. Before 0 and after D the arm is still.

:func:`expert_take` builds the Kuka task's take from the expert's optimal control solution
(a quintic spline through its knots), or one that is not an optimum of any weighting:
time-warped, smoothed or detoured. :func:`truth_trajectory` puts a motion on the optimal
control knots with the recorder's torque discretisation; :func:`sample_stream` turns it
into the samples of a sensor.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

from moirl_ros.core.demo import Trajectory
from moirl_ros.core.errors import InvalidOptionsError
from moirl_ros.core.recording import rnea_efforts
import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.ndimage import gaussian_filter1d

#: Variants of :func:`expert_take`.
VARIANTS = ('optimal', 'time_warped', 'smoothed', 'detoured')
#: Ways a stream carries velocities and efforts (StreamSpec.velocity, StreamSpec.effort).
VELOCITY_MODES = ('none', 'exact', 'noisy', 'partial')
EFFORT_MODES = ('none', 'exact', 'partial')
#: A take's joint speeds stay below this share of the robot's velocity limits: its default
#: duration is the shortest (in steps of DURATION_STEP_S, at least the task's) that does.
SPEED_SHARE = 0.8
DURATION_STEP_S = 0.05
#: Time step (s) at which a take is checked for collisions and the joint limits.
CHECK_DT = 0.005
#: Draws a variant may take to find a collision-free path within the limits.
MAX_DRAWS = 40


# =============================================================================================
# Time scaling and paths
# =============================================================================================


def _min_jerk(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """m(x) = 10 x^3 - 15 x^4 + 6 x^5 on [0, 1] and its first two derivatives."""
    return (x ** 3 * (10.0 - 15.0 * x + 6.0 * x ** 2),
            30.0 * x ** 2 * (1.0 - x) ** 2,
            60.0 * x * (1.0 - x) * (1.0 - 2.0 * x))


@dataclasses.dataclass(frozen=True)
class TimeScaling:
    """A monotone map s(t) from [0, duration] onto [0, span], at rest at both ends.

    s(t) = span m(w(t / duration)) with m the minimum-jerk blend (m' = m'' = 0 at 0 and 1)
    and w(x) = x + warp x (1 - x) a monotone warp of [0, 1] (|warp| < 1): warp > 0 moves
    fast early and slowly late, warp < 0 the other way round, 0 is symmetric. s' and s''
    vanish at both ends whatever the warp. s is 0 before 0 and span after the duration.

    Attributes:
        duration: D (s), > 0.
        span: length of the path parameter's interval, > 0.
        warp: asymmetry, in (-1, 1).
    """

    duration: float
    span: float
    warp: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise InvalidOptionsError(f'duration must be > 0, got {self.duration}')
        if not abs(self.warp) < 1.0:
            raise InvalidOptionsError(f'warp must be in (-1, 1), got {self.warp}')

    def __call__(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return s, s', s'' at times t.

        Args:
            t: (K,) times (s).

        Returns:
            Three (K,) arrays.
        """
        x = np.clip(np.asarray(t, dtype=float) / self.duration, 0.0, 1.0)
        c = self.warp
        w = x + c * x * (1.0 - x)
        dw = 1.0 + c * (1.0 - 2.0 * x)
        m, dm, ddm = _min_jerk(w)
        d = self.duration
        s = self.span * m
        ds = self.span * dm * dw / d
        dds = self.span * (ddm * dw ** 2 - 2.0 * c * dm) / d ** 2
        return s, ds, dds


class Path:
    """A C2 path Q(u) in joint space, u in [0, span]: a quintic spline plus an optional bump.

    Args:
        u: (K,) increasing path parameters of the points, from 0.
        points: (K, n) joint positions the spline interpolates.
        bump: (n,) joint offset at the middle of the path: Q gets bump 16 x^2 (1 - x)^2,
            x = u / span, which leaves both ends where they are; None for none.
    """

    def __init__(self, u: np.ndarray, points: np.ndarray, *, bump: np.ndarray | None = None):
        self.span = float(u[-1])
        self._spline = make_interp_spline(u, points, k=5, axis=0)
        self._d1 = self._spline.derivative(1)
        self._d2 = self._spline.derivative(2)
        self.bump = np.zeros(points.shape[1]) if bump is None else np.asarray(bump, float)

    def __call__(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return Q(u), Q'(u), Q''(u), each (K, n), for (K,) parameters in [0, span]."""
        x = np.asarray(u, dtype=float) / self.span
        phi = 16.0 * x ** 2 * (1.0 - x) ** 2
        dphi = 32.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / self.span
        ddphi = 32.0 * (1.0 - 6.0 * x + 6.0 * x ** 2) / self.span ** 2
        b = self.bump[None, :]
        return (self._spline(u) + phi[:, None] * b, self._d1(u) + dphi[:, None] * b,
                self._d2(u) + ddphi[:, None] * b)


class GroundTruth:
    """A smooth motion known in closed form: q(t), v(t), a(t).

    At rest (q = Q(0), v = a = 0) for t <= 0 and at rest at Q(span) for t >= duration; q,
    v and a are continuous everywhere (C2), also at 0 and at the duration.

    Args:
        path: the path Q(u).
        scaling: the time scaling s(t), whose span is the path's.
        variant: what the motion is ('optimal', 'time_warped', ...), for printing.

    Attributes:
        duration: D (s), the time from leaving rest to coming back to it.
        n: joint count.
        variant: the name given.
        path, scaling: the two parts.
    """

    def __init__(self, path: Path, scaling: TimeScaling, *, variant: str = ''):
        self.path = path
        self.scaling = scaling
        self.variant = variant
        self.duration = float(scaling.duration)
        self.n = int(path.bump.shape[0])

    def _parts(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        s, ds, dds = self.scaling(t)
        return (*self.path(s), ds[:, None], dds[:, None])

    def q(self, t) -> np.ndarray:
        """(K, n) positions (rad) at (K,) times t (s)."""
        return self._parts(t)[0]

    def v(self, t) -> np.ndarray:
        """(K, n) velocities (rad/s) at (K,) times t (s): Q'(s) s'."""
        _, dq, _, ds, _ = self._parts(t)
        return dq * ds

    def a(self, t) -> np.ndarray:
        """(K, n) accelerations (rad/s^2) at (K,) times t (s): Q''(s) s'^2 + Q'(s) s''."""
        _, dq, ddq, ds, dds = self._parts(t)
        return ddq * ds ** 2 + dq * dds

    def states(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return q, v, a at (K,) times t, each (K, n), in one evaluation."""
        q, dq, ddq, ds, dds = self._parts(t)
        return q, dq * ds, ddq * ds ** 2 + dq * dds

    def peak_speed_share(self, velocity_limit: np.ndarray, *, dt: float = CHECK_DT) -> float:
        """Largest |v_j| / velocity_limit_j over the motion (sampled every dt)."""
        t = np.arange(0.0, self.duration + dt, dt)
        return float(np.max(np.abs(self.v(t)) / np.asarray(velocity_limit)[None, :]))


# =============================================================================================
# The Kuka expert's takes
# =============================================================================================


def _shortest_duration(path: Path, warp: float, velocity_limit: np.ndarray,
                       at_least: float) -> float:
    """Shortest duration (a multiple of DURATION_STEP_S, >= at_least) within SPEED_SHARE."""
    unit = GroundTruth(path, TimeScaling(1.0, path.span, warp))
    # Speeds scale as 1 / duration: the unit-duration peak gives the shortest one.
    needed = unit.peak_speed_share(velocity_limit, dt=CHECK_DT / 4) / SPEED_SHARE
    steps = math.ceil(max(needed, at_least) / DURATION_STEP_S - 1e-9)
    return round(steps * DURATION_STEP_S, 9)


def check_take(task, truth: GroundTruth, *, dt: float = CHECK_DT) -> str | None:
    """Return what is wrong with a take in a task's scene, or None.

    Wrong: a knot (every dt over the motion) in collision, outside the joint position
    limits, or faster than SPEED_SHARE of a velocity limit.
    """
    t = np.arange(0.0, truth.duration + dt / 2, dt)
    q, v, _ = truth.states(t)
    traj = Trajectory(xs=np.hstack([q, v]), us=np.zeros((len(t) - 1, truth.n)), dt=dt)
    if (n := task.collisions(traj)):
        return f'{n} knots in collision'
    if (excess := task.limit_violation(traj)) > 0:
        return f'leaves the joint limits by {excess:.3g} rad'
    share = truth.peak_speed_share(task.model.velocityLimit, dt=dt)
    if share > SPEED_SHARE + 1e-9:
        return f'reaches {share:.2f} of a velocity limit'
    return None


def _smoothed_knots(q: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian-smoothed knots with the first and last knot kept where they were."""
    g = gaussian_filter1d(q, sigma, axis=0, mode='nearest')
    x = np.linspace(0.0, 1.0, q.shape[0])[:, None]
    return g + (1.0 - x) * (q[0] - g[0]) + x * (q[-1] - g[-1])


def expert_take(task, *, variant: str = 'optimal', duration_s: float | None = None,
                rng: np.random.Generator | None = None) -> GroundTruth:
    """Return a take of the Kuka task: the expert's path, or a variant that is no optimum.

    The path is a quintic interpolating spline through the knot positions of
    ``task.demonstration()`` (101 knots at dt 0.01: it starts at rest but ends moving),
    traversed with a :class:`TimeScaling`, so the take starts and ends at rest.

    Variants:
        'optimal': the expert's path, symmetric minimum-jerk timing.
        'time_warped': the same path, 1.1-1.5 times slower and asymmetric (warp drawn in
            +-[0.3, 0.6]).
        'smoothed': the spline runs through Gaussian-smoothed knots (sigma 4-10 knots, ends
            kept), which cuts the path's corners (a sigma above about 10 knots cuts
            through the pillar).
        'detoured': a smooth bump (16 x^2 (1 - x)^2 times a random joint offset of norm
            0.1-0.3 rad) is added to the path.
    Each is drawn again (up to MAX_DRAWS times, the random part shrunk from the 20th on)
    until it is collision-free, within the joint position limits and below SPEED_SHARE of
    the velocity limits (:func:`check_take`).

    Args:
        task: the Kuka task (``get_task('kuka')``).
        variant: one of VARIANTS.
        duration_s: D (s); default the shortest multiple of 0.05 s, at least the task's
            duration, within SPEED_SHARE of the velocity limits (the warped variant then
            multiplies it).
        rng: draws the variants' random parts; default ``np.random.default_rng(0)``.

    Returns:
        The take's ground truth.

    Raises:
        InvalidOptionsError: an unknown variant, a duration that is not > 0 or too short
            for the velocity limits, or no acceptable draw.
    """
    if variant not in VARIANTS:
        raise InvalidOptionsError(f'unknown take variant {variant!r}; known {VARIANTS}')
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise InvalidOptionsError(f'duration_s must be > 0, got {duration_s}')
    rng = np.random.default_rng(0) if rng is None else rng
    demo = task.demonstration()
    n = task.model.nq
    knots = np.asarray(demo.xs[:, :n])
    u = demo.times
    vlim = task.model.velocityLimit
    problem = 'no draw'
    for draw in range(MAX_DRAWS if variant != 'optimal' else 1):
        shrink = 1.0 if draw < MAX_DRAWS // 2 else 0.5
        warp, factor, points, bump = 0.0, 1.0, knots, None
        if variant == 'time_warped':
            warp = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 0.6))
            factor = float(rng.uniform(1.1, 1.5))
        elif variant == 'smoothed':
            points = _smoothed_knots(knots, float(rng.uniform(4.0, 10.0)) * shrink)
        elif variant == 'detoured':
            direction = rng.normal(size=n)
            bump = direction / np.linalg.norm(direction) * rng.uniform(0.1, 0.3) * shrink
        path = Path(u, points, bump=bump)
        shortest = _shortest_duration(path, warp, vlim, task.duration_s)
        if duration_s is None:
            duration = shortest * factor
        elif duration_s * factor < shortest - 1e-9:
            raise InvalidOptionsError(
                f'duration_s {duration_s:g} s is too short: the {variant} take needs at '
                f'least {shortest / factor:g} s to stay below {SPEED_SHARE:g} of the '
                'velocity limits')
        else:
            duration = duration_s * factor
        truth = GroundTruth(path, TimeScaling(duration, path.span, warp), variant=variant)
        problem = check_take(task, truth)
        if problem is None:
            return truth
    raise InvalidOptionsError(f'no {variant} take found in {MAX_DRAWS} draws: the last one '
                              f'{problem}')


def truth_trajectory(truth: GroundTruth, model, *, t0: float, dt: float,
                     horizon: int) -> Trajectory:
    """Return the motion on the knots t0 + k dt, k = 0..horizon, as the recorder makes them.

    Positions and velocities are the exact ones at the knots; the torques are
    :func:`moirl_ros.core.recording.rnea_efforts` of them (acceleration (v_{k+1} - v_k) / dt
    on each interval), the discretisation the recorder uses, so that the features of a
    recorded demonstration and of its truth are comparable.

    Args:
        truth: the motion.
        model: pinocchio.Model of the robot (nq == nv == truth.n).
        t0: time of knot 0 on the truth's clock (s; 0 is where the motion starts).
        dt: knot spacing (s).
        horizon: T, the number of intervals.

    Returns:
        Trajectory with xs (T+1, 2n) = [q, v], us (T, n), dt.
    """
    t = t0 + np.arange(int(horizon) + 1) * dt
    q, v, _ = truth.states(t)
    return Trajectory(xs=np.hstack([q, v]), us=rnea_efforts(model, q, v, dt), dt=dt)


# =============================================================================================
# Streams
# =============================================================================================


@dataclasses.dataclass(frozen=True)
class StreamSpec:
    """How a sensor samples a take.

    Attributes:
        rate_hz: sampling rate; the true sampling times are regular at it.
        jitter_s: std (s) of Gaussian noise added to each stamp.
        noise_rad: std (rad) of Gaussian noise added to each position.
        drop_fraction: share of the samples removed (at random).
        duplicate_fraction: share of the samples sent twice (the copy right after the
            original, with its stamp and values).
        rest_before_s: time (s) at rest sampled before the motion.
        rest_after_s: time (s) at rest sampled after it.
        extra_joints: names of joints that are not the robot's (a gripper), sent with
            positions EXTRA_JOINT_POSITION plus noise, zero velocity and effort.
        shuffle_names: each message lists its joints in an order of its own.
        velocity: 'none', 'exact', 'noisy' (exact plus Gaussian noise of std
            velocity_noise) or 'partial' (exact in a random half of the messages, absent
            from the others).
        effort: 'none', 'exact' (inverse dynamics of the exact q, v, a) or 'partial'.
        velocity_noise: std (rad/s) of the 'noisy' velocities.
    """

    rate_hz: float = 250.0
    jitter_s: float = 0.0
    noise_rad: float = 0.0
    drop_fraction: float = 0.05
    duplicate_fraction: float = 0.0
    rest_before_s: float = 0.5
    rest_after_s: float = 0.5
    extra_joints: tuple[str, ...] = ()
    shuffle_names: bool = False
    velocity: str = 'none'
    effort: str = 'none'
    velocity_noise: float = 0.01

    def __post_init__(self):
        for name in ('rate_hz',):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InvalidOptionsError(f'{name} must be > 0, got {value}')
        for name in ('jitter_s', 'noise_rad', 'rest_before_s', 'rest_after_s',
                     'velocity_noise'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise InvalidOptionsError(f'{name} must be >= 0, got {value}')
        for name in ('drop_fraction', 'duplicate_fraction'):
            value = getattr(self, name)
            if not 0.0 <= value < 1.0:
                raise InvalidOptionsError(f'{name} must be in [0, 1), got {value}')
        if self.velocity not in VELOCITY_MODES:
            raise InvalidOptionsError(f'velocity must be one of {VELOCITY_MODES}, got '
                                      f'{self.velocity!r}')
        if self.effort not in EFFORT_MODES:
            raise InvalidOptionsError(f'effort must be one of {EFFORT_MODES}, got '
                                      f'{self.effort!r}')


#: Position (rad or m) of an extra joint.
EXTRA_JOINT_POSITION = 0.02


@dataclasses.dataclass(frozen=True)
class StreamSample:
    """One JointState of a stream.

    Attributes:
        stamp: header stamp (s, source clock): the true sampling time plus jitter.
        names: joint names, in this message's order.
        position: (len(names),) positions.
        velocity: (len(names),) velocities, or (0,) when the message carries none.
        effort: (len(names),) efforts, or (0,) when the message carries none.
        time: the true sampling time (s, source clock), without jitter.
    """

    stamp: float
    names: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    time: float


def sample_times(truth: GroundTruth, spec: StreamSpec) -> np.ndarray:
    """(K,) true sampling times on the truth's clock: regular at rate_hz, from -rest_before_s.

    The last one is at or before duration + rest_after_s.
    """
    period = 1.0 / spec.rate_hz
    span = spec.rest_before_s + truth.duration + spec.rest_after_s
    return -spec.rest_before_s + np.arange(int(math.floor(span / period + 1e-9)) + 1) * period


def _carried(mode: str, k: int, rng: np.random.Generator) -> np.ndarray:
    """(k,) bools: which messages carry a signal given as 'none', 'exact', 'partial', ..."""
    if mode == 'none':
        return np.zeros(k, dtype=bool)
    if mode == 'partial':
        return rng.random(k) < 0.5
    return np.ones(k, dtype=bool)


def sample_stream(truth: GroundTruth, joint_names: Sequence[str], spec: StreamSpec,
                  rng: np.random.Generator, *, t_start: float,
                  model=None) -> list[StreamSample]:
    """Return the JointState samples a sensor makes of a take, in the order they are sent.

    The true sampling times are regular at spec.rate_hz (:func:`sample_times`); each
    sample's stamp is its true time plus Gaussian jitter, so at high rates stamps may go out
    of order (the samples stay in the order of their true times). Then drop_fraction of the
    samples are removed and duplicate_fraction of the rest are sent twice.

    Args:
        truth: the motion.
        joint_names: (truth.n,) the robot's joint names, in the truth's order.
        spec: how the sensor samples.
        rng: all the randomness (jitter, noise, drops, duplicates, orders, partial signals).
        t_start: source-clock time (s) of the truth's time 0, where the motion starts: a
            sample at truth time t has true time t_start + t.
        model: pinocchio.Model of the robot; needed for efforts (spec.effort not 'none').

    Returns:
        The samples.

    Raises:
        InvalidOptionsError: joint_names do not fit the truth, an extra joint is one of
            them, or efforts without a model.
    """
    import pinocchio as pin

    names = tuple(str(n) for n in joint_names)
    extra = tuple(str(n) for n in spec.extra_joints)
    if len(names) != truth.n:
        raise InvalidOptionsError(f'{len(names)} joint names for a motion of {truth.n} joints')
    if set(extra) & set(names) or len(set(names + extra)) != len(names + extra):
        raise InvalidOptionsError(f'joint names repeat: {names} + extra {extra}')
    if spec.effort != 'none' and model is None:
        raise InvalidOptionsError(f"effort {spec.effort!r} needs the robot's model")
    t = sample_times(truth, spec)
    k = t.shape[0]
    exact_q, exact_v, a = truth.states(t)
    q = exact_q + rng.normal(scale=spec.noise_rad, size=exact_q.shape) if spec.noise_rad \
        else exact_q
    v = exact_v
    qx = EXTRA_JOINT_POSITION + (rng.normal(scale=spec.noise_rad, size=(k, len(extra)))
                                 if spec.noise_rad else np.zeros((k, len(extra))))
    if spec.velocity == 'noisy':
        v = v + rng.normal(scale=spec.velocity_noise, size=v.shape)
    has_v = _carried(spec.velocity, k, rng)
    has_tau = _carried(spec.effort, k, rng)
    tau = np.zeros_like(q)
    if has_tau.any():
        data = model.createData()
        for i in np.flatnonzero(has_tau):
            tau[i] = pin.rnea(model, data, exact_q[i], exact_v[i], a[i])
    stamps = t_start + t + (rng.normal(scale=spec.jitter_s, size=k) if spec.jitter_s
                            else 0.0)
    all_names = names + extra
    samples = []
    for i in range(k):
        order = rng.permutation(len(all_names)) if spec.shuffle_names else np.arange(
            len(all_names))
        pos = np.concatenate([q[i], qx[i]])[order]
        vel = np.concatenate([v[i], np.zeros(len(extra))])[order] if has_v[i] else np.zeros(0)
        eff = (np.concatenate([tau[i], np.zeros(len(extra))])[order] if has_tau[i]
               else np.zeros(0))
        samples.append(StreamSample(stamp=float(stamps[i]),
                                    names=tuple(all_names[j] for j in order),
                                    position=pos, velocity=vel, effort=eff,
                                    time=float(t_start + t[i])))
    n_drop = int(round(spec.drop_fraction * k))
    if n_drop:
        dropped = set(rng.choice(k, size=n_drop, replace=False).tolist())
        samples = [s for i, s in enumerate(samples) if i not in dropped]
    n_dup = int(round(spec.duplicate_fraction * len(samples)))
    if n_dup:
        repeated = set(rng.choice(len(samples), size=n_dup, replace=False).tolist())
        samples = [c for i, s in enumerate(samples) for c in ((s, s) if i in repeated else (s,))]
    return samples


def to_arrays(samples: Sequence[StreamSample], joint_names: Sequence[str]) -> tuple:
    """Return the stamps (K,) and positions (K, n) of samples, joints in joint_names' order."""
    stamps = np.array([s.stamp for s in samples])
    q = np.array([[s.position[s.names.index(j)] for j in joint_names] for s in samples])
    return stamps, q


#: The error floor of a feature without a unit hint (goal, xreg, ureg), as a share of its
#: value on the expert's demonstration: a terminal goal distance of a take that ends on the
#: goal is ~0, where a relative error means nothing.
UNITLESS_SHARE = 0.01


@dataclasses.dataclass(frozen=True)
class FeatureError:
    """How far an estimated demonstration's features are from its truth's.

    Attributes:
        names: (n,) feature names.
        errors: (n,) |phi - phi_true| / max(|phi_true|, floor); the floor is the feature's
            knot unit (one knot at an obstacle's surface) where it has one, else
            UNITLESS_SHARE of its value on the expert's demonstration.
    """

    names: tuple[str, ...]
    errors: np.ndarray

    @property
    def worst(self) -> float:
        """The largest error."""
        return float(self.errors.max())

    @property
    def worst_name(self) -> str:
        """The feature with the largest error."""
        return self.names[int(np.argmax(self.errors))]


def feature_error(task, estimate: Trajectory, truth: Trajectory) -> FeatureError:
    """Compare the task's features of an estimated demonstration with its truth's.

    Args:
        task: the arm task (its features and expert demonstration).
        estimate: the recorded demonstration.
        truth: :func:`truth_trajectory` on the same knots.
    """
    ocp = task.make_ocp(x0=truth.xs[0], horizon=estimate.horizon)
    expert = task.make_ocp()
    units = ocp.knot_units()
    floor = np.where(units > 0, units,
                     UNITLESS_SHARE * np.abs(expert.features(task.demonstration())))
    phi, phi_true = ocp.features(estimate), ocp.features(truth)
    return FeatureError(names=tuple(ocp.feature_names),
                        errors=np.abs(phi - phi_true) / np.maximum(np.abs(phi_true), floor))
