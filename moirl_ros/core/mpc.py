"""Model-predictive control on a FeatureOCP: warm-started real-time SQP, weights in place.

The controller solves the problem the IRL learns on: the same features and weights over the
same task duration T dt, ending at the same terminal time. It is a shrinking-horizon MPC: at
time t after the task started, the N knots of the problem span the time left, T dt - t
(never less than ``min_horizon_s``, after which it recedes with that span). Running features
are dt-scaled integrals (eq. 'feat'), so changing the knot spacing keeps the learned
trade-off between running and terminal terms; a receding window of fixed length would pay
the running terms (obstacles, regularisation) for a whole window at the goal, which the
demonstration never did, and settles centimetres short of it.

Each tick warm-starts from the previous plan interpolated to the new knot times and runs a
few SQP iterations (real-time iteration); between ticks the first knot's feedback gains give
the torque for the latest measured state, u(t) - K(t) (x - x(t)) along the plan.

The task clock follows the measurement times given to ``step`` (mpc_node: when each state
arrived), but by at most ``max_tick_gap_s`` from one to the next: when the controller or the
state stream stalls (a busy machine) the task waits for it, instead of the lost time being
taken from what is left, which makes the rest of the motion a rushed one, through obstacles
the full-time plan goes around.
"""

from __future__ import annotations

import dataclasses
import time

from moirl_ros.core.demo import Trajectory
from moirl_ros.core.errors import (InvalidDemonstrationError, InvalidWeightsError,
                                   SolverDivergedError)
from moirl_ros.core.ocp import FeatureOCP
import numpy as np


@dataclasses.dataclass(frozen=True)
class MpcStep:
    """One solve of the model-predictive problem.

    Attributes:
        x0: (nx,) the measured state the problem started from.
        plan: the planned trajectory, xs (N+1, nx), us (N, nu), at spacing plan.dt.
        gains: (N, nu, ndx) feedback gains of every knot.
        iterations: SQP iterations run.
        solve_time_s: wall time of the solve.
        time_left_s: the span of the plan (time to the task's terminal time, or the minimum).
    """

    x0: np.ndarray
    plan: Trajectory
    gains: np.ndarray
    iterations: int
    solve_time_s: float
    time_left_s: float

    def torque(self, x: np.ndarray, elapsed_s: float = 0.0) -> np.ndarray:
        """(nu,) feedback torque u(t) - K(t) (x - x(t)) along the plan.

        Args:
            x: (nx,) measured state.
            elapsed_s: time since the plan's first knot; the reference follows the plan
                (a stale x0 as reference would pull the arm back while the next solve runs).
        """
        xs, us = _interpolate(self.plan, np.array([elapsed_s, elapsed_s]))
        k = min(int(elapsed_s / self.plan.dt), self.gains.shape[0] - 1)
        # Euclidean state (q, v): the state difference is x - x_ref.
        return us[0] - self.gains[k] @ (np.asarray(x, dtype=float) - xs[0])

    def position_error(self, x: np.ndarray, elapsed_s: float = 0.0) -> float:
        """Return how far the robot is from where this plan has it (state (q, v)).

        That is the largest joint-position difference (rad) between x and the plan elapsed_s
        after its first knot.
        """
        xs, _ = _interpolate(self.plan, np.array([elapsed_s, elapsed_s]))
        nq = xs.shape[1] // 2
        return float(np.max(np.abs(np.asarray(x, dtype=float)[:nq] - xs[0, :nq])))


def _interpolate(plan: Trajectory, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """States at ``times`` (N+1,) and controls at ``times[:-1]``, held beyond the plan's end."""
    t_x = np.arange(plan.xs.shape[0]) * plan.dt
    t_u = np.arange(plan.us.shape[0]) * plan.dt
    xs = np.column_stack([np.interp(times, t_x, col) for col in plan.xs.T])
    us = np.column_stack([np.interp(times[:-1], t_u, col) for col in plan.us.T])
    return xs, us


def check_plannable(w):
    """Return ``w`` unless every weight is 0, else raise InvalidWeightsError.

    Any motion is then optimal, and the penalties, scaled by the largest weight, vanish too.
    """
    if not np.any(w):
        raise InvalidWeightsError('every weight is 0: there is no cost to plan with')
    return w


class ModelPredictiveController:
    """Shrinking-horizon SQP on a FeatureOCP (receding once the task time is over).

    Args:
        ocp: the feature-based problem with N knots, built once; its dt is reset every tick.
        duration_s: the task duration T dt the weights were learned for.
        min_horizon_s: the shortest span the plan may have.
        hold_horizon_s: the span once less than min_horizon_s of the task is left (it then
            recedes with it; default min_horizon_s). A short receding span makes stiff
            feedback gains that, with a few ms of latency, destabilise the arm at the goal.
        sqp_iterations: SQP iterations per tick (1 = real-time iteration).
        first_iterations: SQP iterations of the first (cold) solve.
        tol: SQP termination tolerance.
        hold_terminal_cost: while holding (after the task time), pay every terminal term
            also at the rate w_T / hold_horizon_s on its running twin: after the task's end
            every instant is its end. Without it the receding plan needs to reach the goal
            only hold_horizon_s ahead, and the arm settles where the running terms balance,
            farther the cheaper control is (20-50 mm with weights learned from a 3x-torque
            demonstration, 2-3 mm with it; bench/bench_mpc.py, docs/design/mpc_plan.md).
        max_tick_gap_s: the most the task clock advances from one tick to the next (s);
            None: as much as the clock passed to step() did.
    """

    def __init__(self, ocp: FeatureOCP, *, duration_s: float, min_horizon_s: float = 0.2,
                 hold_horizon_s: float | None = None,
                 sqp_iterations: int = 1, first_iterations: int = 50, tol: float = 1e-6,
                 hold_terminal_cost: bool = True, max_tick_gap_s: float | None = None):
        if sqp_iterations < 1 or first_iterations < 1:
            raise ValueError('SQP iteration counts must be >= 1')
        if not (duration_s > 0 and 0 < min_horizon_s <= duration_s):
            raise ValueError(f'need 0 < min_horizon_s <= duration_s, got {min_horizon_s}, '
                             f'{duration_s}')
        self.ocp = ocp
        self.duration_s = float(duration_s)
        self.min_horizon_s = float(min_horizon_s)
        self.hold_horizon_s = float(min_horizon_s if hold_horizon_s is None else hold_horizon_s)
        if not self.hold_horizon_s > 0:
            raise ValueError(f'hold_horizon_s must be > 0, got {hold_horizon_s}')
        if max_tick_gap_s is not None and not max_tick_gap_s > 0:
            raise ValueError(f'max_tick_gap_s must be > 0 or None, got {max_tick_gap_s}')
        self.max_tick_gap_s = None if max_tick_gap_s is None else float(max_tick_gap_s)
        self.sqp_iterations = int(sqp_iterations)
        self.first_iterations = int(first_iterations)
        self.tol = float(tol)
        self._last: MpcStep | None = None
        self._last_tick: float | None = None   # now_s of the last tick; None: task not started
        self._task_time = 0.0                  # task time at the last tick (s)
        self._clock_wait = 0.0
        self.hold_terminal_cost = bool(hold_terminal_cost)
        self._weights = ocp.weights        # the task's weights; the hold adds to them
        self._holding = False
        # (running index, terminal index) of every feature the problem has in both phases
        # (w holds the running features first, then the terminal ones).
        running = [f.name for f in ocp.running]
        self._twins = [(running.index(f.name), ocp.n_running + j)
                       for j, f in enumerate(ocp.terminal) if f.name in running]

    @property
    def holding(self) -> bool:
        """The task time is over and the hold's weights are in the problem."""
        return self._holding

    @property
    def clock_wait_s(self) -> float:
        """How long the task clock has waited for stalled ticks since the task started (s).

        See max_tick_gap_s.
        """
        return self._clock_wait

    @property
    def last(self) -> MpcStep | None:
        """The latest solve, or None before the first."""
        return self._last

    def set_weights(self, w) -> None:
        """Apply new weights in place; the next tick starts from the current plan.

        Raises:
            InvalidWeightsError: as FeatureOCP.check_weights, or every weight is 0 (no cost
                to plan with: any motion is optimal, and the penalties, scaled by the largest
                weight, vanish too).
        """
        w = check_plannable(self.ocp.check_weights(w))
        self._weights = w.copy()
        self.ocp.set_weights(self.hold_weights(w) if self._holding else w)

    def hold_weights(self, w: np.ndarray) -> np.ndarray:
        """(n,) the weights of the hold.

        Each running twin of a terminal term gains w_T / hold_horizon_s (see
        hold_terminal_cost).
        """
        held = np.array(w, dtype=float)
        for run, term in self._twins:
            held[run] += held[term] / self.hold_horizon_s
        return held

    def _set_holding(self, holding: bool) -> None:
        if holding != self._holding:
            self._holding = holding
            self.ocp.set_weights(self.hold_weights(self._weights) if holding else self._weights)

    def restart(self) -> None:
        """Start the task again from the next tick: full duration, cold solve."""
        self._last = None
        self._last_tick = None
        self._task_time = 0.0
        self._clock_wait = 0.0
        self._set_holding(False)
        self.ocp.reset_warm_start()

    def prepare(self, x: np.ndarray, *, guide: Trajectory | None = None) -> MpcStep:
        """Solve the whole task from x without starting the task clock.

        The first tick then warm-starts from this plan, so a slow first solve does not eat
        into the task's time (call it when scene, state and weights are known).

        Args:
            x: (nx,) measured state.
            guide: a motion to start the solver from instead of standing still, e.g. the
                demonstration the weights were learned from: its states and controls,
                stretched to the task duration, are the initial guess (from x, not from the
                guide's own start).
                The cost still decides the plan; the guide decides which local optimum the
                solver finds, i.e. which way around an obstacle (the taught one).

        Raises:
            InvalidDemonstrationError: the guide has another state or control size.
        """
        self.restart()
        init = None if guide is None else self._guide_init(guide)
        return self._solve(x, init=init, iterations=self.first_iterations,
                           time_left=self.duration_s)

    def _guide_init(self, guide: Trajectory) -> Trajectory:
        """Return the guide resampled on the problem's knots over the task duration."""
        if (guide.nx, guide.nu) != (self.ocp.nx, self.ocp.nu):
            raise InvalidDemonstrationError(
                f'guide has {guide.nx} states and {guide.nu} controls, the problem '
                f'{self.ocp.nx} and {self.ocp.nu}')
        span = guide.horizon * guide.dt
        xs, us = _interpolate(guide, np.linspace(0.0, span, self.ocp.horizon + 1))
        return Trajectory(xs=xs, us=us, dt=self.duration_s / self.ocp.horizon)

    def step(self, x: np.ndarray, *, now_s: float | None = None) -> MpcStep:
        """Solve from the measured state.

        Args:
            x: (nx,) measured state.
            now_s: time of the measurement (s, one clock throughout, e.g. a node's clock);
                default time.monotonic(). The first call starts the task clock, which then
                advances by the time from tick to tick, at most max_tick_gap_s and never
                backwards.

        Returns:
            The new plan and its first-knot gains.

        Raises:
            InvalidDemonstrationError: x has the wrong size or is not finite.
            SolverDivergedError: the solve diverged (the next tick then starts cold).
        """
        now_s = time.monotonic() if now_s is None else float(now_s)
        # A clock that went back (a reset simulation, a looped bag) does not rewind the task.
        advance = 0.0 if self._last_tick is None else max(now_s - self._last_tick, 0.0)
        if self.max_tick_gap_s is not None and advance > self.max_tick_gap_s:
            self._clock_wait += advance - self.max_tick_gap_s
            advance = self.max_tick_gap_s
        self._last_tick = now_s
        self._task_time += advance
        time_left = self.duration_s - self._task_time
        holding = time_left < self.min_horizon_s
        if holding:
            time_left = self.hold_horizon_s
        self._set_holding(holding and self.hold_terminal_cost)
        if self._last is None:
            return self._solve(x, init=None, iterations=self.first_iterations,
                               time_left=time_left)
        dt = time_left / self.ocp.horizon
        # A prepared plan starts now (advance 0); a ticked one is shifted by the task time
        # since it was made.
        xs, us = _interpolate(self._last.plan, advance + dt * np.arange(self.ocp.horizon + 1))
        return self._solve(x, init=Trajectory(xs=xs, us=us, dt=dt),
                           iterations=self.sqp_iterations, time_left=time_left)

    def _solve(self, x, *, init: Trajectory | None, iterations: int,
               time_left: float) -> MpcStep:
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape != (self.ocp.nx,) or not np.isfinite(x).all():
            raise InvalidDemonstrationError(
                f'MPC state must be {self.ocp.nx} finite numbers, got {x.size}: {x}')
        self.ocp.set_dt(time_left / self.ocp.horizon)
        if init is None:
            self.ocp.reset_warm_start()
        start = time.perf_counter()
        try:
            solution = self.ocp.solve(x0=x, init=init, max_iter=iterations, tol=self.tol)
        except SolverDivergedError:
            self._last = None
            raise
        elapsed = time.perf_counter() - start
        self._last = MpcStep(x0=x, plan=solution.trajectory, gains=solution.feedback_gains,
                             iterations=solution.iterations, solve_time_s=elapsed,
                             time_left_s=time_left)
        return self._last
