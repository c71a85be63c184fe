"""Feature-based optimal control on Crocoddyl + mim_solvers SQP.

One Crocoddyl cost term per named feature, running and terminal apart. The weights are the
cost items' weights, set in place between solves (one running model object serves every
knot, so one assignment changes all of them). The feature vector of a trajectory is
eq. 'feat': Phi = sum_t dt * phi_s(x_t, u_t) + phi_T(x_T), so that w . Phi equals the
problem's cost (Crocoddyl's IntegratedActionModelEuler scales running costs by dt), plus
the penalties: terms that are not features (the Kuka's joint limits), zero where the
trajectory keeps within them.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

# crocoddyl imports pinocchio, whose boost libraries mim_solvers needs loaded first.
import crocoddyl
import mim_solvers
from moirl_ros.core.demo import Trajectory, validate_trajectory
from moirl_ros.core.errors import InvalidOptionsError, InvalidWeightsError, SolverDivergedError
import numpy as np

RUNNING = 'running'
TERMINAL = 'terminal'


#: Why feature names differ between two problems of one robot: per-pair obstacle features
#: (one per link and box, named by the box; the default is one per link, over all boxes).
_SCENE_HINT = ("; with per-pair obstacle features (named by the scene's boxes) weights and "
               'demonstrations of a scene with other boxes do not fit this problem')


def name_difference(given, expected, *, shown: int = 3) -> str:
    """Return 'unknown [...], missing [...]' of two name collections.

    At most ``shown`` names each (a scene's 37 features would fill a log line twice over).
    """
    def some(names):
        names = sorted(names)
        more = f' and {len(names) - shown} more' if len(names) > shown else ''
        return f'{names[:shown]}{more}'
    given, expected = set(given), set(expected)
    return f'unknown {some(given - expected)}, missing {some(expected - given)}'


@dataclasses.dataclass(frozen=True)
class Feature:
    """One named cost feature.

    Attributes:
        name: unique within its phase, e.g. 'goal', 'obstacle_0'.
        cost: the unweighted Crocoddyl cost, or a tuple of them that share the weight (the
            feature is their sum, e.g. one link's obstacle terms over every box; an empty
            tuple is a feature that is always zero, a link in a scene without boxes);
            FeatureOCP owns the weight.
        unit: typical value of one knot of this feature where it starts to matter (e.g. at an
            obstacle's surface). Used to normalise merits when the demonstration's and
            standing still's values are both zero; 0 means no hint.
    """

    name: str
    cost: crocoddyl.CostModelAbstract | tuple[crocoddyl.CostModelAbstract, ...]
    unit: float = 0.0

    @property
    def parts(self) -> tuple[crocoddyl.CostModelAbstract, ...]:
        """The Crocoddyl costs whose sum is the feature."""
        return tuple(self.cost) if isinstance(self.cost, (tuple, list)) else (self.cost,)

    def part_names(self) -> tuple[str, ...]:
        """Names of the parts in a CostModelSum: the feature's own, or 'name[k]' of a group."""
        if not isinstance(self.cost, (tuple, list)):
            return (self.name,)
        return tuple(f'{self.name}[{k}]' for k in range(len(self.cost)))


@dataclasses.dataclass(frozen=True)
class Penalty:
    """A cost term that is not a feature and is not learned, e.g. joint limits.

    Its weight is ``scale * max(w)``: it follows the scale of the weights, so the solution of
    c w is that of w for every c > 0, as without a penalty (the likelihood favours larger
    weights and the learner leaves their scale free; a fixed weight would make a penalty
    matter less the larger w grows). It enters every knot, running (scaled by dt) and
    terminal.

    Attributes:
        name: unique among the features' and the penalties' names.
        cost: the unweighted Crocoddyl cost, zero where the penalty does not bind.
        scale: weight per unit of max(w), > 0.
    """

    name: str
    cost: crocoddyl.CostModelAbstract
    scale: float


@dataclasses.dataclass(frozen=True)
class OCPSolution:
    """Result of one solve.

    Attributes:
        trajectory: the solution.
        iterations: SQP iterations used.
        converged: whether the solver met its tolerance.
        cost: the problem's cost of the trajectory, w . Phi(trajectory) plus the penalties.
        feedback_gains: (T, nu, ndx) Riccati gains, for tracking/MPC.
    """

    trajectory: Trajectory
    iterations: int
    converged: bool
    cost: float
    feedback_gains: np.ndarray | None


class FeatureOCP:
    """A shooting problem whose cost is w . Phi.

    Feature order (the order of w): 'running/<name>' in the order given, then
    'terminal/<name>' in the order given. Crocoddyl's own maps iterate alphabetically; this
    class never relies on them for order.

    Args:
        state: Crocoddyl state.
        nu: control dimension.
        x0: (nx,) initial state.
        horizon: T, the number of control intervals.
        dt: time step in s.
        running: running features.
        terminal: terminal features.
        make_differential: builds the differential action model around a CostModelSum.
        initial_weights: (n_features,) weights set before any solve; default all 1.
        penalties: cost terms on every knot that are not features (see :class:`Penalty`).
    """

    def __init__(self, *, state, nu: int, x0, horizon: int, dt: float,
                 running: Sequence[Feature], terminal: Sequence[Feature],
                 make_differential: Callable[[crocoddyl.CostModelSum],
                                             crocoddyl.DifferentialActionModelAbstract],
                 initial_weights=None, penalties: Sequence[Penalty] = ()):
        if horizon < 2:
            raise ValueError(f'horizon must be >= 2, got {horizon}')
        if not dt > 0:
            raise ValueError(f'dt must be positive, got {dt}')
        for phase, feats in ((RUNNING, running), (TERMINAL, terminal)):
            names = [f.name for f in feats]
            if len(set(names)) != len(names):
                raise ValueError(f'duplicate {phase} feature names: {names}')
            clash = sorted({p.name for p in penalties} & set(names))
            if clash:
                raise ValueError(f'penalty names {clash} are also {phase} feature names')
        for p in penalties:
            if not (np.isfinite(p.scale) and p.scale > 0):
                raise ValueError(f'penalty {p.name!r}: scale must be > 0, got {p.scale}')
        self.state = state
        self.nx = state.nx
        self.ndx = state.ndx
        self.nu = int(nu)
        self.horizon = int(horizon)
        self.dt = float(dt)
        self.running = tuple(running)
        self.terminal = tuple(terminal)
        self.feature_names = tuple(f'{RUNNING}/{f.name}' for f in self.running) + tuple(
            f'{TERMINAL}/{f.name}' for f in self.terminal)
        self.n_running = len(self.running)
        self.n_features = len(self.feature_names)
        self.penalties = tuple(penalties)

        self._costs_run = crocoddyl.CostModelSum(state, self.nu)
        for f in self.running:
            for part_name, part in zip(f.part_names(), f.parts):
                self._costs_run.addCost(part_name, part, 1.0)
        self._costs_term = crocoddyl.CostModelSum(state, self.nu)
        for f in self.terminal:
            for part_name, part in zip(f.part_names(), f.parts):
                self._costs_term.addCost(part_name, part, 1.0)
        for p in self.penalties:
            self._costs_run.addCost(p.name, p.cost, 1.0)
            self._costs_term.addCost(p.name, p.cost, 1.0)
        self._run_model = crocoddyl.IntegratedActionModelEuler(
            make_differential(self._costs_run), self.dt)
        self._term_model = crocoddyl.IntegratedActionModelEuler(
            make_differential(self._costs_term), 0.0)
        self._x0 = self._check_x0(x0)
        self.problem = crocoddyl.ShootingProblem(
            self._x0.copy(), [self._run_model] * self.horizon, self._term_model)
        self.solver = mim_solvers.SolverSQP(self.problem)
        # Items whose .weight we set, per feature (one running model object serves every
        # knot).
        self._items = [[self._costs_run.costs[n] for n in f.part_names()] for f in self.running
                       ] + [[self._costs_term.costs[n] for n in f.part_names()]
                            for f in self.terminal]
        self._penalty_items = [(costs.costs[p.name], p.scale) for p in self.penalties
                               for costs in (self._costs_run, self._costs_term)]
        # Per-knot data of each feature's parts, flat, and the feature of each part; .cost is
        # the UNWEIGHTED term value.
        run_parts = [n for f in self.running for n in f.part_names()]
        term_parts = [n for f in self.terminal for n in f.part_names()]
        self._run_owner = np.array([i for i, f in enumerate(self.running)
                                    for _ in f.part_names()], dtype=int)
        self._term_owner = np.array([i for i, f in enumerate(self.terminal)
                                     for _ in f.part_names()], dtype=int)
        # One part per feature (no group): the values need no summing.
        self._one_part = (len(run_parts) == self.n_running
                          and len(term_parts) == len(self.terminal))
        # (n_parts, n_running) 0/1: part values -> feature values.
        self._run_sum = (self._run_owner[:, None] == np.arange(self.n_running)).astype(float)
        self._run_data = [[d.differential.costs.costs[n] for n in run_parts]
                          for d in self.problem.runningDatas]
        self._term_data = [self.problem.terminalData.differential.costs.costs[n]
                           for n in term_parts]
        self._weights = np.zeros(self.n_features)
        self._last: Trajectory | None = None
        # (trajectory, run, term) of the last OC-callable solution (see oc()); Trajectory
        # arrays are read-only, so identity keys it safely.
        self._knot_memo: tuple[Trajectory, np.ndarray, np.ndarray] | None = None
        self.set_weights(np.ones(self.n_features) if initial_weights is None
                         else initial_weights)

    # ------------------------------------------------------------------ weights, x0
    @property
    def weights(self) -> np.ndarray:
        """(n_features,) a copy of the weights currently in the problem."""
        return self._weights.copy()

    @property
    def x0(self) -> np.ndarray:
        return self._x0.copy()

    def check_weights(self, w) -> np.ndarray:
        """Validate weights: (n_features,), finite, >= 0. Returns them as a float array."""
        try:
            w = np.asarray(w, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise InvalidWeightsError(f'weights are not numeric: {exc}') from exc
        if w.shape != (self.n_features,):
            raise InvalidWeightsError(
                f'expected {self.n_features} weights ({", ".join(self.feature_names)}), '
                f'got {w.size}')
        bad = ~np.isfinite(w)
        if bad.any():
            names = [self.feature_names[i] for i in np.flatnonzero(bad)]
            raise InvalidWeightsError(f'weights are NaN or infinite for {names}')
        if (w < 0).any():
            names = [self.feature_names[i] for i in np.flatnonzero(w < 0)]
            raise InvalidWeightsError(f'weights must be >= 0; negative for {names}')
        return w

    def weights_from_dict(self, weights: dict) -> np.ndarray:
        """(n_features,) weights from {'running/goal': ..., ...}; every feature is required."""
        unknown = sorted(set(weights) - set(self.feature_names))
        missing = [n for n in self.feature_names if n not in weights]
        if unknown or missing:
            raise InvalidWeightsError(
                f'weights by name: {name_difference(weights, self.feature_names)}'
                + _SCENE_HINT)
        return self.check_weights([weights[n] for n in self.feature_names])

    def set_weights(self, w) -> None:
        """Set the weights in place (no rebuild). Raises InvalidWeightsError."""
        w = self.check_weights(w)
        for parts, wi in zip(self._items, w):
            for item in parts:
                item.weight = float(wi)
        top = float(w.max()) if w.size else 0.0
        for item, scale in self._penalty_items:
            item.weight = scale * top
        self._weights = w

    def _check_x0(self, x0) -> np.ndarray:
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.shape != (self.nx,) or not np.isfinite(x0).all():
            raise ValueError(f'x0 must be a finite ({self.nx},) vector, got {x0}')
        return x0

    def set_x0(self, x0) -> None:
        """Change the initial state of the problem (e.g. for rollouts from another start)."""
        self._x0 = self._check_x0(x0)
        self.problem.x0 = self._x0.copy()

    def set_dt(self, dt: float) -> None:
        """Change the knot spacing in place (one running model serves every knot).

        Running features are dt-scaled integrals (eq. 'feat'), so the same weights keep
        their meaning when the spacing changes; the last solution is kept for warm starts.
        """
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f'dt must be positive and finite, got {dt}')
        self.dt = float(dt)
        self._run_model.dt = self.dt

    # ------------------------------------------------------------------ solving
    def solve(self, w=None, *, x0=None, init: Trajectory | None = None,
              max_iter: int = 100, tol: float = 1e-4) -> OCPSolution:
        """Solve with SQP.

        Args:
            w: (n_features,) weights to set first, or None to keep the current ones.
            x0: (nx,) initial state to set first, or None to keep the current one.
            init: warm start; default the last solution, or x0 held still with zero controls.
            max_iter: SQP iteration cap.
            tol: SQP termination tolerance (KKT residual).

        Returns:
            The solution; converged=False if max_iter was reached.

        Raises:
            InvalidOptionsError: max_iter or tol out of range.
            SolverDivergedError: the solver produced non-finite states, controls or cost.
        """
        if not (isinstance(max_iter, (int, np.integer)) and max_iter >= 0):
            raise InvalidOptionsError(f'max_iter must be an integer >= 0, got {max_iter!r}')
        if not (np.isfinite(tol) and tol > 0):
            raise InvalidOptionsError(f'tol must be a finite number > 0, got {tol!r}')
        if w is not None:
            self.set_weights(w)
        if x0 is not None:
            self.set_x0(x0)
        if init is None:
            init = self._last
        if init is not None:
            validate_trajectory(init, nx=self.nx, nu=self.nu, horizon=self.horizon)
            xs0 = np.array(init.xs)
            xs0[0] = self._x0
            us0 = init.us
        else:
            xs0 = np.tile(self._x0, (self.horizon + 1, 1))
            us0 = np.zeros((self.horizon, self.nu))
        self.solver.termination_tolerance = float(tol)
        converged = bool(self.solver.solve(list(xs0), list(us0), int(max_iter), False))
        xs = np.array(self.solver.xs)
        us = np.array(self.solver.us)
        if not (np.isfinite(xs).all() and np.isfinite(us).all()):
            self._last = None
            raise SolverDivergedError(
                f'SQP diverged (non-finite states or controls) after {self.solver.iter} '
                f'iterations with weights {dict(zip(self.feature_names, self._weights))}')
        traj = Trajectory(xs=xs, us=us, dt=self.dt)
        if converged:
            # SQP stops right after evaluating the problem at its iterate (the KKT test), so
            # the data and the solver's cost already belong to (xs, us).
            cost = float(self.solver.cost)
        else:
            # The last evaluation may be a rejected line-search trial.
            cost = float(self.problem.calc(list(xs), list(us)))
        if not np.isfinite(cost):
            self._last = None
            raise SolverDivergedError(f'SQP solution has non-finite cost {cost}')
        self._last = traj
        gains = np.array(self.solver.K) if self.horizon else None
        return OCPSolution(trajectory=traj, iterations=int(self.solver.iter),
                           converged=converged, cost=cost, feedback_gains=gains)

    def reset_warm_start(self) -> None:
        """Forget the last solution: the next solve without init starts cold."""
        self._last = None

    # ------------------------------------------------------------------ features
    def knot_features(self, traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
        """Unweighted per-knot feature values.

        Returns:
            (T, n_running) running values phi_s(x_t, u_t) (not yet scaled by dt) and
            (n_terminal,) terminal values phi_T(x_T).
        """
        memo = self._knot_memo
        if memo is not None and memo[0] is traj and traj.dt == self.dt:
            return memo[1], memo[2]
        validate_trajectory(traj, nx=self.nx, nu=self.nu, dt=self.dt, horizon=self.horizon)
        self.problem.calc(list(traj.xs), list(traj.us))
        return self._read_knot_values()

    def _read_knot_values(self) -> tuple[np.ndarray, np.ndarray]:
        """(T, n_running), (n_terminal,) unweighted values the problem's data hold now."""
        run = np.array([[d.cost for d in row] for row in self._run_data]).reshape(
            self.horizon, len(self._run_owner))
        term = np.array([d.cost for d in self._term_data]).reshape(len(self._term_owner))
        if not self._one_part:
            run = run @ self._run_sum
            term = np.bincount(self._term_owner, weights=term, minlength=len(self.terminal))
        run.setflags(write=False)
        term.setflags(write=False)
        return run, term

    def features(self, traj: Trajectory) -> np.ndarray:
        """(n_features,) Phi(traj), eq. 'feat' (running terms scaled by dt)."""
        run, term = self.knot_features(traj)
        return np.concatenate([self.dt * run.sum(axis=0), term])

    def truncated_features(self, traj: Trajectory, starts: Sequence[int]) -> np.ndarray:
        """(len(starts), n_features) Phi_d(traj): the features of the suffix from knot d."""
        starts = np.asarray(starts, dtype=int)
        if starts.size and (starts.min() < 0 or starts.max() >= self.horizon):
            raise ValueError(f'suffix starts must lie in [0, {self.horizon - 1}]: {starts}')
        run, term = self.knot_features(traj)
        # Reverse cumulative sum: tail[d] = sum_{t >= d} phi_s(x_t, u_t).
        tail = np.cumsum(run[::-1], axis=0)[::-1]
        out = np.empty((starts.size, self.n_features))
        out[:, :self.n_running] = self.dt * tail[starts]
        out[:, self.n_running:] = term
        return out

    def cost(self, traj: Trajectory, w) -> float:
        """Return the problem's cost of traj under w, evaluated by the Crocoddyl problem itself.

        The cost is w . Phi(traj) plus the penalties (w . Phi alone where traj keeps within
        them).
        """
        w = self.check_weights(w)
        saved = self._weights
        self.set_weights(w)
        try:
            validate_trajectory(traj, nx=self.nx, nu=self.nu, dt=self.dt, horizon=self.horizon)
            return float(self.problem.calc(list(traj.xs), list(traj.us)))
        finally:
            self.set_weights(saved)

    def knot_units(self) -> np.ndarray:
        """(n_features,) the Feature.unit hints as feature values (dt-scaled when running)."""
        return np.array([self.dt * f.unit for f in self.running]
                        + [f.unit for f in self.terminal])

    def standing_still(self, x0=None) -> Trajectory:
        """x0 held at every knot with zero controls (a reference for feature units)."""
        x0 = self._x0 if x0 is None else self._check_x0(x0)
        return Trajectory(xs=np.tile(x0, (self.horizon + 1, 1)),
                          us=np.zeros((self.horizon, self.nu)), dt=self.dt)

    def oc(self, *, x0=None, max_iter: int = 100, tol: float = 1e-4,
           relative_tol: bool = True):
        """Return an OC callable from x0 (default: the current x0).

        The callable is ``oc(w, init) -> Trajectory``.

        Args:
            x0: (nx,) start; default the current x0.
            max_iter: SQP iteration cap per solve.
            tol: SQP tolerance; with relative_tol, per unit of max(w).
            relative_tol: scale tol by max(w). The solution is invariant to the scale of w
                while the KKT residual grows with it; a fixed tolerance is too loose for
                small weights (stops at iteration 0) and too tight for large ones (PM3:
                3.6x the SQP iterations for the same learned cost).
        """
        start = self._x0.copy() if x0 is None else self._check_x0(x0)

        def solve(w, init=None):
            w = self.check_weights(w)
            eff = tol * float(np.max(w)) if relative_tol else tol
            traj = self.solve(w, x0=start, init=init, max_iter=max_iter,
                              tol=max(eff, 1e-12)).trajectory
            # After solve() the problem's data belong to traj (the solver's last evaluation,
            # or solve()'s own for a capped solve): keep the per-knot values, so the
            # learner's features of this sample need no second evaluation.
            self._knot_memo = (traj, *self._read_knot_values())
            return traj
        return solve
