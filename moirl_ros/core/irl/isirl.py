"""IS-IRL (Aghasadeghi and Bretl 2011), as the MO-IRL paper uses it as a baseline.

Their paper: "Maximum entropy inverse reinforcement learning in continuous state spaces with
path integrals"; "IS" for its iterative scaling of the temperature.

The MaxEnt model P(tau) ~ exp(-beta w . Phi(tau)) with the partition function estimated on
a sample set (importance sampling with a uniform proposal: local rollouts and OC solutions
carry no tractable density). Per iteration n:

  1. temperature: beta_n = max(beta_{n-1}, kappa / delta_n), where delta_n is the minimum
     cost difference of the set, min_k |w . (Phi_k - Phi*)|, under the current weights (so
     that the closest sample sits at exp(-kappa) of the demonstration): as samples approach
     the demonstration the exponent gets sharper, and learning stays sensitive to ever
     smaller feature differences (the paper, Sec. IV-A);
  2. weights: the MaxEnt NLL of the demonstration against the WHOLE set at beta_n
     (eq. 'argmin_simp' with the exponent scaled by beta_n), L-BFGS-B from the current w;
  3. sampling: the OC solution with the new weights joins the set.

It stops when beta passes a threshold (the method's only stopping rule, as the paper notes:
not when the weights converge) or at the iteration cap. The first fit (beta = 1, initial
set only) is PI2-IRL's problem without the per-time-step sum: the paper's observation that
"IS-IRL usually starts the iterations where PI2-IRL finishes".
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

from moirl_ros.core.demo import Trajectory
from moirl_ros.core.errors import MoirlError, SolverDivergedError
from moirl_ros.core.irl.arguments import learner_arguments
from moirl_ros.core.irl.metrics import feature_distance
from moirl_ros.core.irl.moirl import subset_starts
from moirl_ros.core.irl.result import IrlResult, IterationRecord
from moirl_ros.core.irl.sampling import (fixed_mask, maxent_fit, noisy_rollouts, sample_diffs,
                                         SampleFitOptions, spread_units)
import numpy as np


@dataclasses.dataclass(frozen=True, kw_only=True)
class IsIrlOptions(SampleFitOptions):
    """Options of IS-IRL.

    Those of :class:`SampleFitOptions` (fit_* per fit, oc_* per OC sample), and

    Attributes:
        n_subsets: suffix starts whose likelihoods are summed (1 = full trajectories only,
            as in Aghasadeghi and Bretl).
        max_iter: iteration cap (OC samples added).
        kappa: exponent of the closest sample at the new temperature.
        beta_max: stop once the temperature beta exceeds this (converged).
        beta_growth: cap on beta_n / beta_{n-1} per iteration.
        delta_floor: lower bound of the minimum cost difference (an OC sample that
            reproduces the demonstration would make beta infinite).
    """

    n_subsets: int = 1
    max_iter: int = 35
    kappa: float = 1.0
    beta_max: float = 1e3
    beta_growth: float = 10.0
    delta_floor: float = 1e-9

    def __post_init__(self):
        super().__post_init__()
        self._check('n_subsets', self.n_subsets >= 1, '>= 1')
        self._check('max_iter', self.max_iter >= 1, '>= 1')
        self._check('kappa', self.kappa > 0, '> 0')
        self._check('beta_max', self.beta_max > 1, '> 1')
        self._check('beta_growth', self.beta_growth > 1, '> 1')
        self._check('delta_floor', self.delta_floor > 0, '> 0')


def min_cost_difference(w: np.ndarray, diffs: np.ndarray) -> float:
    """min_k |w . A_k| over the full-trajectory differences A_k, (M, n)."""
    return float(np.abs(diffs @ w).min())


def isirl(demo: Trajectory, *, features, oc: Callable | None = None,
          options: IsIrlOptions | None = None, rng: np.random.Generator | None = None,
          callback: Callable[[IterationRecord], None] | None = None) -> IrlResult:
    """Learn weights with IS-IRL from one demonstration.

    Args:
        demo: tau*.
        features: the scene's FeatureOCP with neutral weights.
        oc: oc(w, init) -> Trajectory; default features.oc from the demonstration's start
            (the same SQP as MO-IRL's samples).
        options: IsIrlOptions.
        rng: seeded generator (draws the noisy rollouts).
        callback: called with each IterationRecord.

    Returns:
        IrlResult; samples[0] is the initial set followed by the OC sample of each
        iteration, trajectories[0] the last OC sample.
    """
    o, rng = learner_arguments(options, IsIrlOptions, rng, callback)
    t_start = time.perf_counter()
    if oc is None:
        oc = features.oc(x0=demo.xs[0], max_iter=o.oc_max_iter, tol=o.oc_tol)
    starts = subset_starts(features.horizon, o.n_subsets)
    theta = (features.horizon - starts + 1.0) / (features.horizon + 1.0)
    phi_star = features.features(demo)
    samples = noisy_rollouts(features, demo, rng=rng, noise=o.noise)
    blocks = [sample_diffs(features, demo, samples, starts)]        # each (G, M_b, n)
    w = np.full(features.n_features, o.w0)
    fixed = fixed_mask(features.feature_names, o.fixed)
    beta = 1.0
    history: list[IterationRecord] = []
    oc_solves = 0
    last = None
    converged = False
    message = f'iteration cap {o.max_iter} reached'
    for it in range(1, o.max_iter + 1):
        t0 = time.perf_counter()
        diffs = np.concatenate(blocks, axis=1)                        # the whole set
        if it > 1:      # the first fit is at beta = 1 (w0 carries no information)
            delta = max(min_cost_difference(w, diffs[0]), o.delta_floor)
            beta = max(beta, min(o.kappa / delta, o.beta_growth * beta))
        if beta > o.beta_max:
            converged = True
            message = f'converged: temperature {beta:.3g} > {o.beta_max:g}'
            break
        fit = maxent_fit(diffs, w0=w, units=spread_units(diffs), theta=theta / theta.sum(),
                         fixed=fixed, temperature=beta, l1=o.l1, l2=o.l2,
                         upper_bound=o.upper_bound, max_iter=o.fit_max_iter, gtol=o.fit_gtol)
        w_new = fit.weights
        if not (w_new > 0).any():
            raise MoirlError('IS-IRL: every weight is zero (regularisation too strong?)')
        try:
            traj = oc(w_new, last)
        except SolverDivergedError:
            features.reset_warm_start()
            traj = oc(w_new, None)
            oc_solves += 1
        oc_solves += 1
        last = traj
        samples.append(traj)
        blocks.append(sample_diffs(features, demo, [traj], starts))
        phi = features.features(traj)
        e = phi_star - phi
        cost_star = float(w_new @ phi_star)
        record = IterationRecord(
            iteration=it, weights=w_new.copy(), step=w_new - w, alpha=1.0, accepted=True,
            trials=1, m1=0.5 * float(w_new @ e) ** 2, m2=float(np.linalg.norm(e)),
            n_samples=len(samples), oc_solves=oc_solves,
            wall_time_s=time.perf_counter() - t0,
            feature_distance=feature_distance(phi_star, phi),
            cost_gap=float(w_new @ e) / cost_star if cost_star > 0 else np.inf,
            converged=False)
        w = w_new
        history.append(record)
        if callback is not None:
            callback(record)
    if history and converged:
        history[-1] = dataclasses.replace(history[-1], converged=True)
    if last is None:
        raise MoirlError('IS-IRL stopped before its first OC sample')
    return IrlResult(weights=w, feature_names=tuple(features.feature_names),
                     history=tuple(history), oc_solves=oc_solves, converged=converged,
                     message=message, trajectories=(last,), samples=(tuple(samples),),
                     wall_time_s=time.perf_counter() - t_start)
