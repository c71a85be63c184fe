"""Result types shared by MO-IRL and the baselines."""

from __future__ import annotations

import dataclasses

from moirl_ros.core.demo import Trajectory
import numpy as np


@dataclasses.dataclass(frozen=True)
class IterationRecord:
    """One iteration of an IRL algorithm.

    Attributes:
        iteration: 1-based index (0 is the initial solve).
        weights: (n_features,) weights after the iteration.
        step: (n_features,) the step taken, alpha * dw (zeros when rejected).
        alpha: step size of the last trial.
        accepted: whether a step was accepted.
        trials: step-size trials (OC solve rounds) used.
        m1: merit eq. 'm1' of the last trial (summed over demonstrations).
        m2: merit eq. 'm2' of the last trial (per-feature normalised unless the options
            say otherwise).
        n_samples: trajectories in the partition function (all demonstrations).
        oc_solves: OC solves so far (cumulative).
        wall_time_s: wall time of this iteration.
        feature_distance: relative distance of the features: MO-IRL's m2 / ||Phi*||,
            normalised as m2; IS-IRL's and PI2-IRL's raw ||Phi* - Phi|| / ||Phi*|| (they
            have no per-feature units).
        cost_gap: w.(Phi* - Phi~) / w.Phi*, summed over demonstrations (>= 0 when the OC
            solves are optimal).
        converged: the convergence test passed after this iteration.
    """

    iteration: int
    weights: np.ndarray
    step: np.ndarray
    alpha: float
    accepted: bool
    trials: int
    m1: float
    m2: float
    n_samples: int
    oc_solves: int
    wall_time_s: float
    feature_distance: float
    cost_gap: float
    converged: bool


@dataclasses.dataclass(frozen=True)
class IrlResult:
    """What an IRL run returns.

    Attributes:
        weights: (n_features,) learned weights.
        feature_names: names, in the order of weights.
        history: one record per iteration.
        oc_solves: total OC solves.
        converged: the convergence test passed (False: iteration cap or no acceptable step).
        message: why the run stopped.
        trajectories: the final OC solution per demonstration.
        samples: per demonstration, every trajectory sampled (tau_0 first).
        wall_time_s: total wall time of the learning loop.
        stop_test: which test stopped it, for MO-IRL one of moirl.STOP_TESTS ('cost_gap',
            'stall', 'cap', ...); '' where the learner does not say.
    """

    weights: np.ndarray
    feature_names: tuple[str, ...]
    history: tuple[IterationRecord, ...]
    oc_solves: int
    converged: bool
    message: str
    trajectories: tuple[Trajectory, ...] = ()
    samples: tuple[tuple[Trajectory, ...], ...] = ()
    wall_time_s: float = 0.0
    stop_test: str = ''

    @property
    def iterations(self) -> int:
        return len(self.history)

    def weights_by_name(self) -> dict[str, float]:
        return {n: float(w) for n, w in zip(self.feature_names, self.weights)}

    def normalized_weights(self) -> dict[str, float]:
        """Weights divided by their maximum (the OC is invariant to the overall scale)."""
        top = float(np.max(self.weights)) if self.weights.size else 0.0
        scale = top if top > 0 else 1.0
        return {n: float(w) / scale for n, w in zip(self.feature_names, self.weights)}
