"""The baselines' local sample sets and their sample-based MaxEnt likelihood.

PI2-IRL (Kalakrishnan et al. 2013) and IS-IRL (Aghasadeghi and Bretl 2011) need an initial
set of non-optimal trajectories around the demonstration. The paper generates 20 noisy
rollouts "in the parametrisation of the optimal trajectory", with the local sampling of
STOMP (Kalakrishnan et al. 2011). Here: the demonstration's controls plus smooth noise
drawn from STOMP's covariance R^-1 (R = A^T A, A the finite-difference acceleration matrix:
noise that is smooth and vanishes at both ends), integrated from the demonstration's x0
through the OC problem's own running action models, so that every sample is dynamically
consistent and local (DMP-like).

Both baselines then fit weights to the MaxEnt likelihood of the demonstration against the
set (eq. 'argmin_simp' of the MO-IRL paper), reusing MO-IRL's log-sum-exp objective.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

from moirl_ros.core.demo import Trajectory, validate_trajectory
from moirl_ros.core.errors import InvalidOptionsError, MoirlError, SolverDivergedError
from moirl_ros.core.irl.moirl import step_objective
import numpy as np
from scipy.optimize import minimize


def stomp_covariance(horizon: int) -> np.ndarray:
    """(T, T) STOMP's smooth-noise covariance R^-1 scaled to a unit maximum variance.

    R = A^T A with A the (T + 2, T) second-order finite-difference matrix of the controls
    padded with zeros at both ends (Kalakrishnan et al. 2011, eq. for the control cost).
    """
    if horizon < 2:
        raise InvalidOptionsError(f'horizon must be >= 2, got {horizon}')
    a = np.zeros((horizon + 2, horizon))
    for i in range(horizon):
        a[i:i + 3, i] = (1.0, -2.0, 1.0)
    cov = np.linalg.inv(a.T @ a)
    return cov / cov.diagonal().max()


def smooth_noise(rng: np.random.Generator, *, n: int, horizon: int,
                 sigma: np.ndarray) -> np.ndarray:
    """(n, T, nu) smooth Gaussian noise, per control dimension j with std <= sigma[j].

    Args:
        rng: the only source of randomness.
        n: number of noise sequences.
        horizon: T.
        sigma: (nu,) largest standard deviation per control dimension (at mid-horizon).
    """
    sigma = np.asarray(sigma, dtype=float).reshape(-1)
    chol = np.linalg.cholesky(stomp_covariance(horizon) + 1e-12 * np.eye(horizon))
    z = rng.standard_normal((n, horizon, sigma.size))
    return np.einsum('st,ntj->nsj', chol, z) * sigma


def integrate_controls(features, x0, us) -> Trajectory:
    """Roll controls out through the running action model of a FeatureOCP.

    Args:
        features: a FeatureOCP (its ``problem`` holds the discretised dynamics).
        x0: (nx,) start state.
        us: (T, nu) controls.

    Returns:
        The trajectory x_{t+1} = f(x_t, u_t), x_0 = x0.

    Raises:
        SolverDivergedError: the integration produced non-finite states.
    """
    problem = features.problem
    us = np.asarray(us, dtype=float)
    if us.shape != (features.horizon, features.nu):
        raise InvalidOptionsError(f'controls must be ({features.horizon}, {features.nu}), '
                                  f'got {us.shape}')
    xs = np.empty((features.horizon + 1, features.nx))
    xs[0] = np.asarray(x0, dtype=float)
    for t, (model, data) in enumerate(zip(problem.runningModels, problem.runningDatas)):
        model.calc(data, xs[t], us[t])
        xs[t + 1] = data.xnext
    if not np.isfinite(xs).all():
        raise SolverDivergedError('noisy rollout diverged (non-finite states)')
    return Trajectory(xs=xs, us=us.copy(), dt=features.dt)


@dataclasses.dataclass(frozen=True, kw_only=True)
class RolloutNoise:
    """How the initial local sample set is drawn.

    Attributes:
        n: number of noisy rollouts (the paper: 20).
        scale: noise std per control dimension, as a fraction of the spread (std over time)
            of the demonstration's control in that dimension.
        floor: lower bound of that spread, as a fraction of the largest one (keeps a
            dimension with constant control noisy).
    """

    n: int = 20
    scale: float = 0.05
    floor: float = 0.05

    def __post_init__(self):
        if self.n < 1:
            raise InvalidOptionsError(f'RolloutNoise.n must be >= 1, got {self.n}')
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise InvalidOptionsError(f'RolloutNoise.scale must be > 0, got {self.scale}')
        if not 0 <= self.floor <= 1:
            raise InvalidOptionsError(f'RolloutNoise.floor must be in [0, 1]: {self.floor}')


@dataclasses.dataclass(frozen=True, kw_only=True)
class SampleFitOptions:
    """Options both baselines share: the initial sample set, the MaxEnt fit, the OC solves.

    Attributes:
        w0: initial weight of every feature (start of the fit; the value of features the
            sample set cannot identify).
        noise: the initial local sample set (20 noisy rollouts).
        fixed: features whose weight stays at w0. Path-integral IRL takes the control cost
            as known (PI2 ties it to the exploration noise, lambda R^-1 = Sigma); it also
            pins the scale of w. Names missing from the problem are ignored.
        l1: L1 weight on the scaled weights (feature selection).
        l2: L2 weight on the scaled weights (keeps the optimum bounded when the set is
            separable along a feature).
        upper_bound: optional w <= upper_bound (the paper bounds the Kuka weights by 1).
        fit_max_iter: L-BFGS-B iteration cap per fit.
        fit_gtol: L-BFGS-B projected-gradient tolerance.
        oc_max_iter: SQP iteration cap per OC solve.
        oc_tol: SQP tolerance per OC solve, per unit of max(w).
    """

    w0: float = 0.01
    noise: RolloutNoise = dataclasses.field(default_factory=RolloutNoise)
    fixed: tuple[str, ...] = ('running/ureg',)
    l1: float = 1e-3
    l2: float = 1e-2
    upper_bound: float | None = None
    fit_max_iter: int = 500
    fit_gtol: float = 1e-8
    oc_max_iter: int = 100
    oc_tol: float = 1e-4

    def _check(self, option: str, ok: bool, requirement: str) -> None:
        if not ok:
            raise InvalidOptionsError.out_of_range(type(self).__name__, option,
                                                   getattr(self, option), requirement)

    def __post_init__(self):
        self._check('w0', np.isfinite(self.w0) and self.w0 > 0, '> 0')
        self._check('l1', self.l1 >= 0, '>= 0')
        self._check('l2', self.l2 >= 0, '>= 0')
        self._check('upper_bound', self.upper_bound is None or self.upper_bound > 0,
                    '> 0 or None')
        self._check('fit_max_iter', self.fit_max_iter >= 1, '>= 1')
        self._check('fit_gtol', self.fit_gtol > 0, '> 0')
        self._check('oc_max_iter', self.oc_max_iter >= 1, '>= 1')
        self._check('oc_tol', self.oc_tol > 0, '> 0')

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)


def noisy_rollouts(features, demo: Trajectory, *, rng: np.random.Generator,
                   noise: RolloutNoise | None = None) -> list[Trajectory]:
    """Return the initial local sample set: the demonstration's controls plus STOMP noise.

    The controls are rolled out from the demonstration's start through the problem's
    dynamics.

    Args:
        features: the scene's FeatureOCP.
        demo: tau*, (T+1, nx) states and (T, nu) controls.
        rng: seeded generator.
        noise: RolloutNoise (default 20 rollouts at 0.05 of the control spread).

    Returns:
        noise.n trajectories, each dynamically consistent with the OC problem.
    """
    noise = noise or RolloutNoise()
    validate_trajectory(demo, nx=features.nx, nu=features.nu, dt=features.dt,
                        horizon=features.horizon)
    spread = demo.us.std(axis=0)
    top = float(spread.max()) if spread.size else 0.0
    if not top > 0:
        top = max(float(np.abs(demo.us).max()), 1.0)
    spread = np.maximum(spread, noise.floor * top)
    eps = smooth_noise(rng, n=noise.n, horizon=features.horizon, sigma=noise.scale * spread)
    return [integrate_controls(features, demo.xs[0], demo.us + e) for e in eps]


# ---------------------------------------------------------------------------- likelihood
def sample_diffs(features, demo: Trajectory, samples: Sequence[Trajectory],
                 starts: Sequence[int]) -> np.ndarray:
    """(G, M, n) A_gi = Phi_{i,d_g} - Phi*_{d_g} of M samples for G suffix starts."""
    star = features.truncated_features(demo, starts)
    return np.stack([features.truncated_features(s, starts) - star for s in samples], axis=1)


def fixed_mask(feature_names: Sequence[str], fixed: Sequence[str]) -> np.ndarray:
    """(n,) bool mask of the named features.

    Names the problem lacks are ignored: one default serves tasks with and without a control
    cost.
    """
    return np.array([n in set(fixed) for n in feature_names], dtype=bool)


def spread_units(diffs: np.ndarray) -> np.ndarray:
    """(n,) per-feature scale of a sample set: max |A_gij|; 0 where the set has no spread.

    The fit runs on v = u * w (v . A/u = w . A), so that one regularisation weight treats
    features that differ by six orders of magnitude (obstacles vs. control effort) alike.
    """
    return np.abs(diffs).reshape(-1, diffs.shape[-1]).max(axis=0)


@dataclasses.dataclass(frozen=True)
class Fit:
    """Result of :func:`maxent_fit`.

    Attributes:
        weights: (n,) fitted weights.
        nll: the likelihood term at the optimum.
        iterations: L-BFGS-B iterations.
        success: whether L-BFGS-B met its tolerance.
    """

    weights: np.ndarray
    nll: float
    iterations: int
    success: bool


def maxent_fit(diffs: np.ndarray, *, w0: np.ndarray, units: np.ndarray, theta=None,
               fixed=None, temperature: float = 1.0, l1: float = 0.0, l2: float = 0.0,
               upper_bound: float | None = None, max_iter: int = 500,
               gtol: float = 1e-8) -> Fit:
    """Minimise the sample-based MaxEnt NLL of the demonstration over w >= 0.

    The NLL is

        sum_g theta_g log(1 + sum_i exp(-temperature w . A_gi)) + l1 |v|_1 + l2/2 ||v||^2

    with v = units * w (features without spread are held at w0: the set cannot identify
    them; so are the ``fixed`` ones). theta defaults to 1/G (the per-time-step average of
    PI2-IRL's loss).

    Args:
        diffs: (G, M, n) A_gi.
        w0: (n,) start (and value of unidentifiable features).
        units: (n,) feature scales (:func:`spread_units`).
        theta: (G,) group weights.
        fixed: (n,) bool, weights held at w0 (the path-integral control cost).
        temperature: the inverse temperature beta of the exponent (IS-IRL's schedule).
        l1, l2: regularisation of v.
        upper_bound: optional w <= upper_bound (the paper's bound on the Kuka).
        max_iter, gtol: L-BFGS-B settings.
    """
    g, m, n = diffs.shape
    theta = np.full(g, 1.0 / g) if theta is None else np.asarray(theta, dtype=float)
    free = units > 0
    if fixed is not None:
        free &= ~np.asarray(fixed, dtype=bool)
    scale = np.where(free, units, 1.0)
    scaled = diffs / scale                                # A / u: O(1) entries
    mask = np.ones((g, m), dtype=bool)
    v0 = np.where(free, w0 * scale, 0.0)
    hi = [None if upper_bound is None else upper_bound * s for s in scale]
    bounds = [(0.0, h) if f else (v, v) for f, h, v in zip(free, hi, v0)]
    v0 = np.array([min(v, b[1]) if b[1] is not None else v for v, b in zip(v0, bounds)])

    def fun(v):
        value, grad = step_objective(temperature * v, scaled, mask, theta)
        grad = temperature * grad
        value += l1 * v.sum() + 0.5 * l2 * v @ v
        return value, grad + l1 + l2 * v

    res = minimize(fun, v0, jac=True, method='L-BFGS-B', bounds=bounds,
                   options={'maxiter': max_iter, 'gtol': gtol})
    v = res.x
    if not np.isfinite(v).all():
        raise MoirlError('MaxEnt fit produced non-finite weights')
    w = np.where(free, v / scale, w0)
    nll, _ = step_objective(temperature * v, scaled, mask, theta)
    return Fit(weights=np.maximum(w, 0.0), nll=float(nll), iterations=int(res.nit),
               success=bool(res.success))
