"""PI2-IRL (Kalakrishnan et al. 2013), as the MO-IRL paper uses it as a baseline.

Kalakrishnan, Pastor, Righetti and Schaal 2013, "Learning objective functions for
manipulation".

The demonstration is taken as the mean of a path-integral (PI2) policy; its probability at
every time step t against K local samples is the softmax of the negative costs-to-go

    P_t(tau*) = exp(-S_t(tau*)) / (exp(-S_t(tau*)) + sum_k exp(-S_t(tau_k))),
    S_t(tau) = w . Phi_t(tau)   (the features of the suffix from knot t),

and the weights minimise the negative log of the product over time steps plus an L1 term
(their eq. for the IOC loss; L1 for feature selection). The loss is convex in w. The sample
set is fixed: the 20 noisy rollouts around the demonstration (no OC samples, no iteration),
so one L-BFGS-B solve learns the weights and one OC solve shows the result.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

from moirl_ros.core.demo import Trajectory
from moirl_ros.core.errors import MoirlError
from moirl_ros.core.irl.arguments import learner_arguments
from moirl_ros.core.irl.metrics import feature_distance
from moirl_ros.core.irl.moirl import subset_starts
from moirl_ros.core.irl.result import IrlResult, IterationRecord
from moirl_ros.core.irl.sampling import (fixed_mask, maxent_fit, noisy_rollouts, sample_diffs,
                                         SampleFitOptions, spread_units)
import numpy as np


@dataclasses.dataclass(frozen=True, kw_only=True)
class Pi2IrlOptions(SampleFitOptions):
    """Options of PI2-IRL.

    Those of :class:`SampleFitOptions` (one fit, one final OC solve), and

    Attributes:
        n_steps: time steps t whose cost-to-go likelihood is summed (equidistant suffix
            starts); None = every knot, as in Kalakrishnan et al.
    """

    n_steps: int | None = None

    def __post_init__(self):
        super().__post_init__()
        self._check('n_steps', self.n_steps is None or self.n_steps >= 1, '>= 1 or None')


def pi2irl(demo: Trajectory, *, features, oc: Callable | None = None,
           options: Pi2IrlOptions | None = None, rng: np.random.Generator | None = None,
           callback: Callable[[IterationRecord], None] | None = None) -> IrlResult:
    """Learn weights with PI2-IRL from one demonstration.

    Args:
        demo: tau*.
        features: the scene's FeatureOCP with neutral weights (dynamics and features).
        oc: oc(w, init) -> Trajectory for the final solve; default features.oc from the
            demonstration's start.
        options: Pi2IrlOptions.
        rng: seeded generator (draws the noisy rollouts).
        callback: called with the single IterationRecord.

    Returns:
        IrlResult; history has one record (the fit is one convex solve), samples[0] is the
        initial set, trajectories[0] the OC solution with the learned weights.
    """
    o, rng = learner_arguments(options, Pi2IrlOptions, rng, callback)
    t0 = time.perf_counter()
    if oc is None:
        oc = features.oc(x0=demo.xs[0], max_iter=o.oc_max_iter, tol=o.oc_tol)
    samples = noisy_rollouts(features, demo, rng=rng, noise=o.noise)
    n_steps = features.horizon if o.n_steps is None else o.n_steps
    starts = subset_starts(features.horizon, n_steps)
    diffs = sample_diffs(features, demo, samples, starts)            # (G, K, n)
    w0 = np.full(features.n_features, o.w0)
    fit = maxent_fit(diffs, w0=w0, units=spread_units(diffs),
                     fixed=fixed_mask(features.feature_names, o.fixed), l1=o.l1, l2=o.l2,
                     upper_bound=o.upper_bound, max_iter=o.fit_max_iter, gtol=o.fit_gtol)
    w = fit.weights
    if not (w > 0).any():
        raise MoirlError('PI2-IRL: every weight is zero (regularisation too strong?)')
    traj = oc(w, None)
    phi_star = features.features(demo)
    phi = features.features(traj)
    e = phi_star - phi
    wall = time.perf_counter() - t0
    cost_star = float(w @ phi_star)
    record = IterationRecord(
        iteration=1, weights=w.copy(), step=w - w0, alpha=1.0, accepted=True, trials=1,
        m1=0.5 * float(w @ e) ** 2, m2=float(np.linalg.norm(e)), n_samples=len(samples),
        oc_solves=1, wall_time_s=wall, feature_distance=feature_distance(phi_star, phi),
        cost_gap=float(w @ e) / cost_star if cost_star > 0 else np.inf,
        converged=fit.success)
    if callback is not None:
        callback(record)
    message = (f'fit {"converged" if fit.success else "stopped"} after {fit.iterations} '
               f'L-BFGS-B iterations on {len(samples)} samples x {len(starts)} time steps')
    return IrlResult(weights=w, feature_names=tuple(features.feature_names), history=(record,),
                     oc_solves=1, converged=fit.success, message=message,
                     trajectories=(traj,), samples=(tuple(samples),),
                     wall_time_s=time.perf_counter() - t0)
