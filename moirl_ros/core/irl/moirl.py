"""MO-IRL (Algorithm 1 of the paper), as a stateful stepper and as a function.

The learner sees, per demonstration, only the demonstrated trajectory tau*, a feature map
(Phi and the truncated Phi_d of any trajectory) and an OC callable oc(w, init) -> Trajectory.
It never sees the weights that made the demonstration.

Per iteration (paper's equation labels):
  1. step direction: minimise eq. 'delta_w_reg' over dw, with gamma (eq. 'gamma') inside a
     log-sum-exp, suffix subsets d in D weighted by theta_d (eq. 'delta_w_samp'), elastic
     net lambda |dw|_1 + beta/2 ||dw||^2; L-BFGS-B on dw = p - q with p, q >= 0 (with one
     sample and no regularisation the minimiser is a vertex of the step box, taken exactly).
  2. step acceptance: OC(w + alpha dw); accept on m1 (eq. 'm1': Armijo c1 and curvature c2
     from m1'(alpha)) or on m2 (eq. 'm2') lower than before; else alpha <- alpha / 4, at
     most 10 trials, then stop.
  3. the accepted trajectory joins the sample set; the last L enter the partition function.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable, Protocol, Sequence

from moirl_ros.core.demo import Trajectory, validate_trajectory
from moirl_ros.core.errors import (InvalidOptionsError, InvalidWeightsError,
                                   LearningFinishedError, MoirlError, SolverDivergedError)
from moirl_ros.core.irl.arguments import learner_arguments
from moirl_ros.core.irl.identifiability import feature_families, fill_unidentified
from moirl_ros.core.irl.result import IrlResult, IterationRecord
from moirl_ros.core.ocp import name_difference
import numpy as np
from scipy.optimize import minimize

OcCallable = Callable[[np.ndarray, 'Trajectory | None'], Trajectory]


class FeatureMap(Protocol):
    """What the learner needs from a FeatureOCP (which implements it)."""

    feature_names: tuple[str, ...]
    n_features: int
    nx: int
    nu: int
    dt: float
    horizon: int

    def features(self, traj: Trajectory) -> np.ndarray:
        ...

    def truncated_features(self, traj: Trajectory, starts: Sequence[int]) -> np.ndarray:
        ...


@dataclasses.dataclass(frozen=True, kw_only=True)
class MoIrlOptions:
    """Options of MO-IRL.

    The defaults are the measured best (see docs); ``paper()`` gives the paper-literal method
    and ``ablation(name)`` the variants of the paper's Fig. 3.

    Attributes:
        w0: initial weight of every feature (Algorithm 1 line 1).
        max_iter: iteration cap, counted from the latest added demonstration.
        n_subsets: N, the number of suffix starts d in D (1 = no sub-sampling).
        l1: lambda of the elastic net (eq. 'delta_w_reg').
        l2: beta of the elastic net.
        window: L, how many of the latest samples enter the partition function; None = all.
        shrink_floor: f; the step is bounded by dw >= -(1 - f) w (f = 0 is the paper's
            dw > -w; f = 0.5 lets a weight at most halve per step).
        max_growth: if set, w + dw <= max_growth * w (a weight at most doubles for 2).
        upper_bound: if set, the paper's optional bound w + dw <= upper_bound.
        sign_flip_damping: halve a weight's allowed step range when its step changes sign.
        step_acceptance: False accepts alpha = 1 always (ablation).
        c1: Armijo constant on m1.
        relative_m1: m1 = 0.5 (w.(Phi* - Phi~) / w.Phi*)^2 instead of eq. 'm1'. Eq. 'm1'
            falls when every weight shrinks alike, which changes no OC solution: learning
            resumed from fitted weights (irl_node after a restart) accepted such steps until
            the weights collapsed. Off by default: from w0 it measured slightly worse (Kuka
            9/15 against 10/15 successes over 15 expert weightings, PM3 9/12 against 10/12).
        c2: curvature (Wolfe) constant on m1.
        alpha_factor: alpha <- alpha * alpha_factor after a rejected trial.
        max_trials: step-size trials before the algorithm stops.
        skip_m1_if_ascent: skip the m1 test when m1'(0) >= 0 (then m1 cannot certify
            progress: a collapsing step passes Armijo).
        m2_initial: 'inf' (Algorithm 1 line 3: the first step passes m2) or 'current' (m2
            of tau_0).
        normalize_merits: m2 and the feature distance on per-feature normalised features
            (unit = max of the demonstration's and standing still's value, else the
            feature's unit hint) instead of raw ones.
        feature_tol: converged when the relative feature distance is below this.
        weight_tol: converged when ||alpha dw|| / ||w|| is below this.
        cost_gap_tol: converged when w.(Phi* - Phi~) / w.Phi* is below this; None to skip.
        cost_gap_one_sided: converge on the cost gap only when it is >= 0. A negative gap
            means the demonstration is cheaper under w than the OC solution: the solver sits
            in a worse local minimum (e.g. the wrong side of an obstacle), so w does not yet
            reproduce the demonstration.
        stall_window: K of the stall test: stop at the best attainable match when, over the
            last K iterations, neither the best feature distance nor the best |cost gap|
            (since the latest demonstration) fell by more than stall_tol of its value K
            iterations before. A take that is no optimum of any weighting (a person's, a
            recorded MPC run) keeps a cost gap > 0 that no weighting removes; the paper has
            no convergence test for it (docs/learning_stop.md). None disables the test.
        stall_tol: relative improvement over stall_window iterations below which a merit
            has stalled.
        lbfgs_max_iter: L-BFGS-B iteration cap of the step direction.
        lbfgs_gtol: L-BFGS-B projected-gradient tolerance.
        w0_jitter: relative uniform jitter of w0 drawn from the rng (0: deterministic).
        unidentified_prior: None (the paper: untouched weights stay where they are) or
            'family_max': before every OC solve, a feature that the demonstrations and all
            samples left at zero gets the largest weight of an activated feature of its
            family (moirl_ros.core.irl.identifiability; the likelihood does not depend on
            such weights).
    """

    w0: float = 0.01
    max_iter: int = 30
    n_subsets: int = 20
    l1: float = 1e-6
    l2: float = 1e-2
    window: int | None = None
    shrink_floor: float = 0.5
    max_growth: float | None = None
    upper_bound: float | None = None
    sign_flip_damping: bool = False
    step_acceptance: bool = True
    c1: float = 1e-4
    c2: float = 0.9
    alpha_factor: float = 0.25
    max_trials: int = 10
    skip_m1_if_ascent: bool = True
    m2_initial: str = 'inf'
    normalize_merits: bool = True
    feature_tol: float = 1e-2
    weight_tol: float = 1e-3
    cost_gap_tol: float | None = 1e-2
    cost_gap_one_sided: bool = False
    stall_window: int | None = 4
    stall_tol: float = 0.15
    lbfgs_max_iter: int = 200
    lbfgs_gtol: float = 1e-8
    w0_jitter: float = 0.0
    unidentified_prior: str | None = None
    relative_m1: bool = False

    def __post_init__(self):
        def check(option, ok, requirement):
            if not ok:
                raise InvalidOptionsError.out_of_range('MoIrlOptions', option,
                                                       getattr(self, option), requirement)
        check('w0', np.isfinite(self.w0) and self.w0 > 0, '> 0')
        check('max_iter', self.max_iter >= 1, '>= 1')
        check('n_subsets', self.n_subsets >= 1, '>= 1')
        check('l1', self.l1 >= 0, '>= 0')
        check('l2', self.l2 >= 0, '>= 0')
        check('window', self.window is None or self.window >= 1, '>= 1 or None')
        check('shrink_floor', 0 <= self.shrink_floor < 1, 'in [0, 1)')
        check('max_growth', self.max_growth is None or self.max_growth > 1, '> 1 or None')
        check('upper_bound', self.upper_bound is None or self.upper_bound > 0, '> 0 or None')
        check('c1', 0 < self.c1 < 1, 'in (0, 1)')
        check('c2', self.c1 < self.c2 < 1, f'in (c1, 1) = ({self.c1}, 1)')
        check('alpha_factor', 0 < self.alpha_factor < 1, 'in (0, 1)')
        check('max_trials', self.max_trials >= 1, '>= 1')
        check('m2_initial', self.m2_initial in ('inf', 'current'), "'inf' or 'current'")
        check('feature_tol', self.feature_tol >= 0, '>= 0')
        check('weight_tol', self.weight_tol >= 0, '>= 0')
        check('cost_gap_tol', self.cost_gap_tol is None or self.cost_gap_tol >= 0,
              '>= 0 or None')
        check('stall_window', self.stall_window is None or self.stall_window >= 1,
              '>= 1 or None')
        check('stall_tol', np.isfinite(self.stall_tol) and 0 <= self.stall_tol < 1, 'in [0, 1)')
        check('lbfgs_max_iter', self.lbfgs_max_iter >= 1, '>= 1')
        check('lbfgs_gtol', self.lbfgs_gtol > 0, '> 0')
        check('w0_jitter', self.w0_jitter >= 0, '>= 0')
        check('unidentified_prior', self.unidentified_prior in (None, 'family_max'),
              "None or 'family_max'")

    def replace(self, **changes) -> 'MoIrlOptions':
        return dataclasses.replace(self, **changes)

    @classmethod
    def paper(cls, **changes) -> 'MoIrlOptions':
        """Return the paper-literal method (Section IV-A): L = 1, N = 20, dw > -w, raw merits.

        The paper has no stall test (stall_window None).
        """
        base = {'window': 1, 'shrink_floor': 0.0, 'skip_m1_if_ascent': False, 'm2_initial': 'inf',
                'normalize_merits': False, 'relative_m1': False, 'stall_window': None}
        return cls(**{**base, **changes})

    ABLATIONS = ('full', 'no_subsampling', 'no_regularization', 'no_step_acceptance', 'none',
                 'subsampling_only')

    def ablation(self, name: str) -> 'MoIrlOptions':
        """Return these options without one part, or parts (the paper's Fig. 3).

        Parts: 'full' (unchanged), 'no_subsampling' (N = 1), 'no_regularization'
        (lambda = beta = 0), 'no_step_acceptance' (alpha = 1 always), 'none' (all three
        removed), 'subsampling_only' (regularisation and step acceptance removed). The
        paper's panels are FIG3_PANELS.
        """
        parts = {'full': {}, 'no_subsampling': {'n_subsets': 1},
                 'no_regularization': {'l1': 0.0, 'l2': 0.0},
                 'no_step_acceptance': {'step_acceptance': False}}
        parts['none'] = {k: v for p in list(parts.values()) for k, v in p.items()}
        parts['subsampling_only'] = {**parts['no_regularization'],
                                     **parts['no_step_acceptance']}
        if name not in parts:
            raise InvalidOptionsError(f'unknown ablation {name!r}; known {self.ABLATIONS}')
        return self.replace(**parts[name])


#: The paper's Fig. 3 (PM2), panel -> (ablation, caption): (a) no step acceptance, no
#: regularisation, no sub-sampling; (b) (a) with sub-sampling; (c) (b) with step acceptance;
#: (d) (b) with regularisation; (e) the full method.
FIG3_PANELS = {
    'a': ('none', 'no step acceptance, regularisation or sub-sampling'),
    'b': ('subsampling_only', '(a) with sub-sampling'),
    'c': ('no_regularization', '(b) with step acceptance'),
    'd': ('no_step_acceptance', '(b) with regularisation'),
    'e': ('full', 'the full method'),
}

#: The paper's ordering of the panels' results (Sec. IV-A): each pair (better, worse) holds
#: as "at least as many usable costs".
FIG3_ORDER = (('b', 'a'), ('c', 'b'), ('d', 'b'), ('e', 'c'), ('e', 'd'))


def subset_starts(horizon: int, n_subsets: int) -> np.ndarray:
    """D: n_subsets suffix starts equidistant in [0, T), d_0 = 0 (the full trajectory)."""
    n = min(n_subsets, horizon)
    return np.unique(np.floor(np.arange(n) * horizon / n).astype(int))


def subset_weights(horizon: int, starts: np.ndarray) -> np.ndarray:
    """theta_d = (T - d + 1) / (T + 1), favouring longer suffixes (Section III-D)."""
    return (horizon - starts + 1.0) / (horizon + 1.0)


def step_objective(v: np.ndarray, diffs: np.ndarray, mask: np.ndarray,
                   theta: np.ndarray) -> tuple[float, np.ndarray]:
    """Likelihood term of eq. 'delta_w_reg' at v = w + dw, and its gradient in v.

    gamma_i exp(-dw . A_i) = exp(-(w + dw) . A_i) (eq. 'gamma'), so with z_gi = -v . A_gi
    the term of group g (one demonstration, one suffix start d) is
    theta_g log(1 + sum_i exp(z_gi)), computed as a log-sum-exp with a zero entry (gamma can
    overflow: with OC solutions optimal for w, gamma >= 1).

    Args:
        v: (n,) weights w + dw.
        diffs: (G, M, n) A_gi = Phi_{i,d} - Phi*_d, zero-padded.
        mask: (G, M) True for real samples.
        theta: (G,) group weights theta_d.

    Returns:
        value and (n,) gradient.
    """
    z = -np.einsum('gmn,n->gm', diffs, v)
    z = np.where(mask, z, -np.inf)
    top = np.maximum(z.max(axis=1), 0.0)                 # (G,)
    ez = np.exp(z - top[:, None])                        # (G, M), 0 on padding
    denom = np.exp(-top) + ez.sum(axis=1)                # (G,)
    value = float(theta @ (top + np.log(denom)))
    p = ez * (theta / denom)[:, None]                    # theta_g * softmax_gi
    grad = -np.einsum('gm,gmn->n', p, diffs)
    return value, grad


def lbfgsb_step(w: np.ndarray, diffs: np.ndarray, mask: np.ndarray, theta: np.ndarray, *,
                p_ub: np.ndarray, q_ub: np.ndarray, l1: float, l2: float, max_iter: int,
                gtol: float) -> np.ndarray:
    """(n,) dw minimising eq. 'delta_w_reg' over -q_ub <= dw <= p_ub, by L-BFGS-B.

    The L1 term is smooth after splitting dw = p - q with p, q >= 0 (|dw| = p + q at the
    optimum).

    Args:
        w: (n,) current weights.
        diffs, mask, theta: the partition set, as in ``step_objective``.
        p_ub: (n,) largest increase per weight (inf: unbounded).
        q_ub: (n,) largest decrease per weight.
        l1, l2: lambda and beta of the elastic net.
        max_iter, gtol: L-BFGS-B iteration cap and projected-gradient tolerance.
    """
    n = w.size
    bounds = [(0.0, None if np.isinf(b) else float(b)) for b in p_ub] + [
        (0.0, float(b)) for b in q_ub]

    def fun(x):
        dw = x[:n] - x[n:]
        value, g = step_objective(w + dw, diffs, mask, theta)
        value += l1 * x.sum() + 0.5 * l2 * dw @ dw
        g = g + l2 * dw
        return value, np.concatenate([g + l1, -g + l1])

    res = minimize(fun, np.zeros(2 * n), jac=True, method='L-BFGS-B', bounds=bounds,
                   options={'maxiter': max_iter, 'gtol': gtol})
    return res.x[:n] - res.x[n:]


def box_vertex_step(diff: np.ndarray, p_ub: np.ndarray, q_ub: np.ndarray) -> np.ndarray | None:
    """Return the exact minimiser of eq. 'delta_w_reg' for ONE sample and no regularisation.

    The objective is then theta log(1 + exp(-(w + dw) . A)), strictly decreasing in
    (w + dw) . A, which is linear in dw: over the box -q_ub <= dw <= p_ub the minimiser is
    the vertex that maximises dw . A (the paper's Kuka setting, L = 1, N = 1, no
    regularisation, where L-BFGS-B reaches the same vertex in ~2 ms; test_core_moirl).

    Args:
        diff: (n,) A = Phi~ - Phi* of the sample.
        p_ub: (n,) largest increase per weight (inf: unbounded).
        q_ub: (n,) largest decrease per weight.

    Returns:
        (n,) dw, or None when the vertex is at infinity (an unbounded increase along A > 0).
    """
    up = diff > 0
    if not np.isfinite(p_ub[up]).all():
        return None
    return np.where(up, p_ub, np.where(diff < 0, -q_ub, 0.0))


#: What ends MO-IRL, as IrlResult.stop_test names it: the converged tests (cost gap,
#: feature distance, weight change, 'several' of them at once, the stall test), no acceptable
#: step size, the iteration cap, or a stop from outside (MoIrl.stop).
STOP_TESTS = ('cost_gap', 'feature_distance', 'weight_change', 'several', 'stall', 'no_step',
              'cap', 'stopped')


@dataclasses.dataclass
class _Demo:
    """Per-demonstration state of the learner."""

    trajectory: Trajectory
    features: FeatureMap
    oc: OcCallable
    starts: np.ndarray            # (N,) D
    theta: np.ndarray             # (N,)
    phi_star: np.ndarray          # (n,) Phi*
    phi_star_d: np.ndarray        # (N, n) Phi*_d
    units: np.ndarray             # (n,) merit normalisation
    current: Trajectory           # latest accepted OC solution tau_t
    phi: np.ndarray               # (n,) Phi(tau_t)
    samples: list                 # Trajectory list, tau_0 first
    sample_diffs: list            # (N, n) arrays Phi_{i,d} - Phi*_d


class MoIrl:
    """MO-IRL as a stepper, for online use.

    ``add_demonstration`` then ``step()`` until ``done``; a demonstration added later
    continues from the current weights.

    Args:
        feature_names: names of the features, in the order of w.
        options: MoIrlOptions (default: the measured best).
        rng: the only source of randomness (used by options.w0_jitter).
        weights0: (n,) initial weights instead of options.w0.
        callback: called with each IterationRecord.
    """

    def __init__(self, feature_names: Sequence[str], *, options: MoIrlOptions | None = None,
                 rng: np.random.Generator | None = None, weights0=None,
                 callback: Callable[[IterationRecord], None] | None = None):
        self.options, self.rng = learner_arguments(options, MoIrlOptions, rng, callback)
        self.feature_names = tuple(feature_names)
        self.n = len(self.feature_names)
        if self.n == 0:
            raise InvalidWeightsError('no features')
        if len(set(self.feature_names)) != self.n:
            repeated = sorted({f for f in self.feature_names if self.feature_names.count(f) > 1})
            raise InvalidWeightsError(f'feature names repeat: {repeated}')
        if weights0 is None:
            w = np.full(self.n, self.options.w0)
            if self.options.w0_jitter:
                w *= 1.0 + self.options.w0_jitter * self.rng.uniform(-1, 1, self.n)
        else:
            w = self._check_weights(weights0, 'weights0')
            if (w <= 0).any():
                raise InvalidWeightsError('weights0 must be > 0: a zero weight never grows '
                                          'back under the multiplicative bounds')
        self._w = w
        self.callback = callback
        self._demos: list[_Demo] = []
        self._history: list[IterationRecord] = []
        self._oc_solves = 0
        self._m1_best = np.inf
        self._m2_best = np.inf
        self._range = np.ones(self.n)       # sign_flip_damping: per-weight step range scale
        self._last_step = np.zeros(self.n)
        self._families = feature_families(self.feature_names)
        self._identified = np.zeros(self.n, dtype=bool)   # activated by a demo or sample
        self._done = False
        self._converged = False
        self._message = 'no demonstration yet'
        self._stop_test = ''
        self._bests: list[tuple[float, float]] = []   # stall test: (distance, |gap|) bests
        self._wall = 0.0
        self._history_at_add = 0            # len(history) when the latest demo was added

    # ------------------------------------------------------------------ public state
    @property
    def weights(self) -> np.ndarray:
        """(n,) current weights, as a copy."""
        return self._w.copy()

    @property
    def done(self) -> bool:
        return self._done

    @property
    def converged(self) -> bool:
        return self._converged

    def stop(self, message: str, *, test: str = 'stopped') -> None:
        """End learning (e.g. after a failed OC solve); the accepted weights stay.

        A new demonstration starts it again.

        Args:
            message: why.
            test: the STOP_TESTS entry it counts as ('stopped': from outside the learner).
        """
        if test not in STOP_TESTS:
            raise MoirlError(f'unknown stop test {test!r}; known {STOP_TESTS}')
        self._done = True
        self._message = message
        self._stop_test = test

    @property
    def message(self) -> str:
        return self._message

    @property
    def stop_test(self) -> str:
        """Which test ended learning (STOP_TESTS); '' while it runs."""
        return self._stop_test

    @property
    def history(self) -> tuple[IterationRecord, ...]:
        return tuple(self._history)

    @property
    def n_demonstrations(self) -> int:
        return len(self._demos)

    def _check_weights(self, w, what: str) -> np.ndarray:
        w = np.asarray(w, dtype=float).reshape(-1)
        if w.shape != (self.n,):
            raise InvalidWeightsError(f'{what}: expected {self.n} weights, got {w.size}')
        if not np.isfinite(w).all():
            raise InvalidWeightsError(f'{what}: NaN or infinite weights')
        if (w < 0).any():
            raise InvalidWeightsError(f'{what}: negative weights')
        return w

    # ------------------------------------------------------------------ demonstrations
    def add_demonstration(self, trajectory: Trajectory, *, features: FeatureMap,
                          oc: OcCallable | None = None, units=None) -> int:
        """Add a demonstration; learning continues from the current weights.

        Args:
            trajectory: tau*, validated against the feature map (nx, nu, dt, T).
            features: its feature map (e.g. the FeatureOCP of its scene, neutral weights).
            oc: oc(w, init) -> Trajectory from the demonstration's start; default
                ``features.oc(x0=trajectory.xs[0])``.
            units: (n,) merit normalisation; default computed (see MoIrlOptions).

        Returns:
            The index of the demonstration.

        Raises:
            InvalidDemonstrationError, InvalidWeightsError, SolverDivergedError.
        """
        if tuple(features.feature_names) != self.feature_names:
            if set(features.feature_names) == set(self.feature_names):
                raise InvalidWeightsError("the feature map has the learner's features in "
                                          'another order')
            raise InvalidWeightsError(
                "its features are not the learner's: "
                f'{name_difference(features.feature_names, self.feature_names)}; per-pair '
                "obstacle features are named by the scene's boxes: one learner learns over "
                "scenes with the same boxes (obstacle_features 'per_link', the default, has "
                'the same features in every scene)')
        validate_trajectory(trajectory, nx=features.nx, nu=features.nu, dt=features.dt,
                            horizon=features.horizon)
        if oc is None:
            oc = features.oc(x0=trajectory.xs[0])
        starts = subset_starts(features.horizon, self.options.n_subsets)
        phi_star_d = features.truncated_features(trajectory, starts)
        phi_star = phi_star_d[0]
        self._identified |= phi_star != 0
        self._w = self._prior(self._w)
        if units is None:
            units = self._units(features, trajectory, phi_star)
        else:
            units = np.asarray(units, dtype=float).reshape(-1)
            if units.shape != (self.n,) or not (units > 0).all():
                raise InvalidWeightsError('units must be (n,) positive values')
        tau0 = self._solve(oc, self._w, None, len(self._demos))      # Algorithm 1 line 2
        phi0_d = features.truncated_features(tau0, starts)
        demo = _Demo(trajectory=trajectory, features=features, oc=oc, starts=starts,
                     theta=subset_weights(features.horizon, starts), phi_star=phi_star,
                     phi_star_d=phi_star_d, units=units, current=tau0, phi=phi0_d[0],
                     samples=[], sample_diffs=[])
        self._demos.append(demo)
        self._add_sample(demo, tau0, phi0_d)
        # Merits change with the demonstration set: start their memory afresh (line 3).
        self._m1_best = np.inf
        self._m2_best = (np.inf if self.options.m2_initial == 'inf'
                         else self._merits(self._w, [d.phi for d in self._demos])[1])
        self._done = False
        self._converged = False
        self._message = 'running'
        self._stop_test = ''
        self._bests = []
        self._history_at_add = len(self._history)
        return len(self._demos) - 1

    def _units(self, features, trajectory, phi_star) -> np.ndarray:
        """Per-feature unit: the larger of |Phi*| and |Phi(standing still)|.

        Where both are zero, the feature's unit hint; else 1e-3 of the largest unit.
        """
        units = np.abs(phi_star)
        if hasattr(features, 'standing_still'):
            still = features.standing_still(trajectory.xs[0])
            units = np.maximum(units, np.abs(features.features(still)))
        if hasattr(features, 'knot_units'):
            units = np.where(units > 0, units, features.knot_units())
        top = units.max()
        return np.where(units > 0, units, 1e-3 * top if top > 0 else 1.0)

    def _solve(self, oc, w, init, k) -> Trajectory:
        traj = oc(w, init)
        self._oc_solves += 1
        if not isinstance(traj, Trajectory):
            raise MoirlError(f'oc returned {type(traj).__name__}, expected a Trajectory')
        if not (np.isfinite(traj.xs).all() and np.isfinite(traj.us).all()):
            raise SolverDivergedError(
                f'OC solve for demonstration {k} diverged: non-finite trajectory')
        return traj

    def _add_sample(self, demo: _Demo, traj: Trajectory, phi_d: np.ndarray) -> None:
        """Line 19 for one demonstration: traj with its (N, n) features Phi_d joins the set."""
        demo.samples.append(traj)
        self._identified |= phi_d[0] != 0
        demo.sample_diffs.append(phi_d - demo.phi_star_d)

    def _prior(self, w: np.ndarray) -> np.ndarray:
        """options.unidentified_prior applied to (n,) weights w."""
        if self.options.unidentified_prior is None:
            return w
        return fill_unidentified(w, self._identified, self._families)

    # ------------------------------------------------------------------ step direction
    def _partition_set(self):
        """(G, M, n) diffs, (G, M) mask, (G,) theta over the last L samples of each demo."""
        L = self.options.window
        blocks = [np.stack(d.sample_diffs[-L:] if L else d.sample_diffs, axis=1)
                  for d in self._demos]                          # each (N_k, M_k, n)
        G = sum(b.shape[0] for b in blocks)
        M = max(b.shape[1] for b in blocks)
        diffs = np.zeros((G, M, self.n))
        mask = np.zeros((G, M), dtype=bool)
        g = 0
        for b in blocks:
            diffs[g:g + b.shape[0], :b.shape[1]] = b
            mask[g:g + b.shape[0], :b.shape[1]] = True
            g += b.shape[0]
        theta = np.concatenate([d.theta for d in self._demos])
        return diffs, mask, theta

    def step_direction(self) -> np.ndarray:
        """(n,) dw minimising eq. 'delta_w_reg' within the step bounds."""
        o = self.options
        w = self._w
        diffs, mask, theta = self._partition_set()
        q_ub = (1.0 - o.shrink_floor) * w * self._range
        p_ub = np.full(self.n, np.inf)
        if o.max_growth is not None:
            p_ub = np.minimum(p_ub, (o.max_growth - 1.0) * w * self._range)
        if o.upper_bound is not None:
            p_ub = np.minimum(p_ub, np.maximum(o.upper_bound - w, 0.0))
        dw = None
        if mask.sum() == 1 and o.l1 == 0 and o.l2 == 0:
            dw = box_vertex_step(diffs[mask][0], p_ub, q_ub)
        if dw is None:
            dw = lbfgsb_step(w, diffs, mask, theta, p_ub=p_ub, q_ub=q_ub, l1=o.l1, l2=o.l2,
                             max_iter=o.lbfgs_max_iter, gtol=o.lbfgs_gtol)
        if not np.isfinite(dw).all():
            raise MoirlError('step direction is not finite')
        return dw

    # ------------------------------------------------------------------ merits
    def _merits(self, w, phis) -> tuple[float, float, float, float]:
        """Return m1, m2, relative feature distance and cost gap over all demonstrations.

        m1 is eq. 'm1' and m2 eq. 'm2', for weights w and features phis (one (n,) per
        demonstration).
        """
        m1 = 0.0
        sq = 0.0
        ref = 0.0
        gap = 0.0
        cost_star = 0.0
        for d, phi in zip(self._demos, phis):
            e = d.phi_star - phi
            m1 += 0.5 * (float(w @ e) / self._m1_scale(w, d)) ** 2
            u = d.units if self.options.normalize_merits else 1.0
            sq += float(np.sum((e / u) ** 2))
            ref += float(np.sum((d.phi_star / u) ** 2))
            gap += float(w @ e)
            cost_star += float(w @ d.phi_star)
        m2 = np.sqrt(sq)
        dist = m2 / np.sqrt(ref) if ref > 0 else m2
        return m1, m2, dist, (gap / cost_star if cost_star > 0 else np.inf)

    def _dm1(self, w, dw, phis) -> float:
        """Return dm1/dalpha = sum_k g_k (Phi*_k - Phi~_k) . dw with g_k = w . (Phi*_k - Phi~_k).

        By the envelope theorem the trajectory's own change does not enter (FINDINGS).
        """
        total = 0.0
        for d, phi in zip(self._demos, phis):
            e = d.phi_star - phi
            if self.options.relative_m1:
                # r = w.e / w.Phi*: dr = (dw.e (w.Phi*) - (w.e)(dw.Phi*)) / (w.Phi*)^2.
                c = self._m1_scale(w, d)
                r = float(w @ e) / c
                total += r * (float(e @ dw) * c - float(w @ e) * float(d.phi_star @ dw)) / c**2
            else:
                total += float(w @ e) * float(e @ dw)
        return total

    def _m1_scale(self, w, d) -> float:
        """Return the divisor of the cost difference in m1: w . Phi* (relative_m1), else 1."""
        if not self.options.relative_m1:
            return 1.0
        return max(float(w @ d.phi_star), 1e-300)

    # ------------------------------------------------------------------ one iteration
    def step(self) -> IterationRecord:
        """One iteration of Algorithm 1 (lines 6-20).

        Raises:
            LearningFinishedError: the learner has terminated (see ``message``).
            MoirlError: no demonstration yet.
        """
        if not self._demos:
            raise MoirlError('add a demonstration before stepping')
        if self._done:
            raise LearningFinishedError(f'learning has finished: {self._message}')
        o = self.options
        t0 = time.perf_counter()
        w = self._w
        dw = self.step_direction()
        phis0 = [d.phi for d in self._demos]
        m1_0, _, _, _ = self._merits(w, phis0)
        dm1_0 = self._dm1(w, dw, phis0)
        use_m1 = not (o.skip_m1_if_ascent and dm1_0 >= 0)
        alpha = 1.0
        accepted = False
        trials = 0
        m1 = m2 = dist = gap = np.nan
        trajs = []
        phi_ds = []
        w_new = w
        for trials in range(1, o.max_trials + 1):
            w_new = self._prior(np.maximum(w + alpha * dw, 0.0))   # clip round-off below 0
            trajs = [self._solve(d.oc, w_new, d.current, k) for k, d in enumerate(self._demos)]
            # Phi_d at d_0 = 0 is Phi: one feature evaluation per sample serves both.
            phi_ds = [d.features.truncated_features(t, d.starts)
                      for d, t in zip(self._demos, trajs)]
            phis = [p[0] for p in phi_ds]
            m1, m2, dist, gap = self._merits(w_new, phis)
            if not o.step_acceptance:
                accepted = True
                break
            m1_ok = False
            if use_m1:
                armijo = m1 <= m1_0 + o.c1 * alpha * dm1_0
                curvature = self._dm1(w_new, dw, phis) >= o.c2 * dm1_0
                m1_ok = armijo and curvature
            if m1_ok or m2 < self._m2_best:
                accepted = True
                break
            alpha *= o.alpha_factor
        step = np.zeros(self.n)
        if accepted:
            step = w_new - w
            if o.sign_flip_damping:
                flipped = np.sign(step) * np.sign(self._last_step) < 0
                self._range[flipped] *= 0.5
            self._last_step = step
            self._w = w_new
            self._m1_best, self._m2_best = m1, m2
            for d, t, phi_d in zip(self._demos, trajs, phi_ds):
                d.current, d.phi = t, phi_d[0]
                self._add_sample(d, t, phi_d)            # line 19
            weight_change = np.linalg.norm(step) / max(np.linalg.norm(w), 1e-300)
            reasons = {}
            if dist < o.feature_tol:
                reasons['feature_distance'] = f'feature distance {dist:.3g} < {o.feature_tol}'
            if weight_change < o.weight_tol:
                reasons['weight_change'] = f'weight change {weight_change:.3g} < {o.weight_tol}'
            if o.cost_gap_tol is not None and abs(gap) < o.cost_gap_tol and not (
                    o.cost_gap_one_sided and gap < 0):
                reasons['cost_gap'] = f'cost gap {gap:.3g} < {o.cost_gap_tol}'
            if reasons:
                self._done = self._converged = True
                self._message = 'converged: ' + '; '.join(reasons.values())
                self._stop_test = next(iter(reasons)) if len(reasons) == 1 else 'several'
            else:
                self._stall_test(dist, gap)
        else:
            self._done = True
            self._stop_test = 'no_step'
            self._message = f'no acceptable step in {o.max_trials} trials'
        # The cap is per demonstration set: a demonstration added later gets its own budget.
        if not self._done and len(self._history) + 1 - self._history_at_add >= o.max_iter:
            self._done = True
            self._stop_test = 'cap'
            self._message = f'iteration cap {o.max_iter} reached'
        wall = time.perf_counter() - t0
        self._wall += wall
        record = IterationRecord(
            iteration=len(self._history) + 1, weights=self._w.copy(), step=step, alpha=alpha,
            accepted=accepted, trials=trials, m1=float(m1), m2=float(m2),
            n_samples=sum(len(d.samples[-o.window:] if o.window else d.samples)
                          for d in self._demos),
            oc_solves=self._oc_solves, wall_time_s=wall, feature_distance=float(dist),
            cost_gap=float(gap), converged=self._converged)
        self._history.append(record)
        if self.callback is not None:
            self.callback(record)
        return record

    def _stall_test(self, dist: float, gap: float) -> None:
        """Stop at the best attainable match when both merits' bests have stalled.

        The bests (feature distance, |cost gap|) since the latest demonstration, after each
        accepted step, are compared with theirs stall_window steps before (docs/learning_stop.md).
        """
        o = self.options
        if o.stall_window is None:
            return
        best = (min(dist, self._bests[-1][0]) if self._bests else dist,
                min(abs(gap), self._bests[-1][1]) if self._bests else abs(gap))
        self._bests.append(best)
        if len(self._bests) <= o.stall_window:
            return
        before = self._bests[-1 - o.stall_window]
        if all(now >= (1.0 - o.stall_tol) * then for now, then in zip(best, before)):
            self._done = self._converged = True
            self._stop_test = 'stall'
            self._message = (
                f'converged: best attainable match, the best feature distance {best[0]:.3g} and '
                f'|cost gap| {best[1]:.3g} fell by less than {o.stall_tol:g} of their values '
                f'over the last {o.stall_window} iterations')

    def run(self) -> IrlResult:
        """Step until done; returns the result."""
        while not self._done:
            self.step()
        return self.result()

    def result(self) -> IrlResult:
        return IrlResult(weights=self._w.copy(), feature_names=self.feature_names,
                         history=tuple(self._history), oc_solves=self._oc_solves,
                         converged=self._converged, message=self._message,
                         trajectories=tuple(d.current for d in self._demos),
                         samples=tuple(tuple(d.samples) for d in self._demos),
                         wall_time_s=self._wall, stop_test=self._stop_test)


def moirl(demonstrations: Trajectory | Sequence[Trajectory], *, features: FeatureMap,
          oc: OcCallable | Sequence[OcCallable] | None = None,
          options: MoIrlOptions | None = None, rng: np.random.Generator | None = None,
          weights0=None, callback: Callable[[IterationRecord], None] | None = None
          ) -> IrlResult:
    """Learn cost weights from one or more demonstrations (Algorithm 1).

    Args:
        demonstrations: tau* or a list of them (the likelihood sums over them).
        features: the feature map of the scene (a FeatureOCP with neutral weights).
        oc: oc(w, init) -> Trajectory per demonstration (a callable or a list of them);
            default: features.oc from each demonstration's start.
        options: MoIrlOptions.
        rng: seeded generator, the only source of randomness.
        weights0: initial weights instead of options.w0.
        callback: progress, called with each IterationRecord.

    Returns:
        IrlResult with the learned weights and the history.
    """
    demos = [demonstrations] if isinstance(demonstrations, Trajectory) else list(
        demonstrations)
    if not demos:
        raise MoirlError('no demonstration given')
    if oc is None or callable(oc):
        ocs = [oc] * len(demos)
    else:
        ocs = list(oc)
        if len(ocs) != len(demos):
            raise MoirlError(f'{len(ocs)} OC callables for {len(demos)} demonstrations')
    t0 = time.perf_counter()
    learner = MoIrl(features.feature_names, options=options, rng=rng, weights0=weights0,
                    callback=callback)
    for demo, f in zip(demos, ocs):
        learner.add_demonstration(demo, features=features, oc=f)
    result = learner.run()
    return dataclasses.replace(result, wall_time_s=time.perf_counter() - t0)
