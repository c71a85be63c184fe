#!/usr/bin/env python3
"""How demonstrations are estimated from real streams: the estimators side by side.

Takes with exact ground truth (moirl_ros.core.takes: the Kuka expert's path and three
variants that are no optimum) are sampled as real drivers do (positions only, 5 % dropped,
2 % sent twice, stamp jitter, position noise), on seeds that were not used to choose the
defaults (docs/recording.md: GCV's gamma and the knot spacing were chosen on seeds 0-2 of
another generator). Each stream is cut by the recorder's segmenter and estimated on the
same knots by:

  interpolate   the cubic spline through the samples (the recorder's estimator for clean
                streams, and its only one before the smoothing one); samples whose stamp is
                not after the previous one are dropped first, as that recorder did
  gcv-1.0       the penalised spline with plain GCV (gamma 1)
  gcv-1.4       GCV with gamma 1.4
  knots-10ms    gcv-1.4 with knots every 10 ms instead of 20 ms
  steady        the default: gcv-1.4 after the stamps are put back on the ticks of the
                source's steady clock where they scatter by less than 1/8 of its period
  tracking      (--with-tracking) the issue's alternative: the dynamically feasible
                trajectory closest to the samples, a Crocoddyl problem on the same knots
                (tracking_estimate): the robot's forward dynamics with Euler steps of dt,
                each knot's position pulled to a local line fit of the samples near it
                (weighted by 1/sigma^2 of recording.position_noise), plus
                TRACKING_WEIGHT * ureg (0.5 ||u - g(q)||^2 integrated), solved by
                mim_solvers SQP from the spline estimate; xs, us are its solution

Per cell (rate x jitter x noise) it prints the largest feature error over the takes
(takes.feature_error: |phi - phi_true| / max(|phi_true|, floor)), and for the segmentation
how many takes were cut as exactly one motion by the recorder's segmenter ('new') and by the
rule it replaced ('old': speed from sample-to-sample differences). Last, the median time of
one estimate. No DDS: bench/bench_takes.py runs the same takes through the real nodes.

    python bench/bench_estimation.py [--rates 50 100 250 500 1000] [--jitters 0 1 2]
        [--noises 0 5e-5 2e-4] [--seeds 100 101] [--variants optimal time_warped ...]
        [--with-tracking [--tracking-weights 30 100 300 1000]]

TRACKING_WEIGHT (1000) was chosen on seeds 0-2, one column per weight, as the smallest
worst feature error of the weights tried (every weight fails where stamp jitter meets a
noise-free stream: recording.position_noise does not see jitter):

    python bench/bench_estimation.py --rates 50 250 500 --jitters 0 2 --noises 0 2e-4 \
        --seeds 0 1 2 --with-tracking --tracking-weights 100 300 1000
"""

from __future__ import annotations

import argparse
import time

# crocoddyl imports pinocchio, whose boost libraries mim_solvers needs loaded first.
import crocoddyl
import mim_solvers
from moirl_ros.core import recording, takes
from moirl_ros.core.demo import Trajectory
from moirl_ros.core.errors import InvalidDemonstrationError
from moirl_ros.core.tasks import get_task
import numpy as np
import pinocchio as pin

THRESHOLD = 0.05
STILL_TIME = 0.25
DT = 0.01
ESTIMATORS = {
    'interpolate': {'estimator': 'interpolate'},
    'gcv-1.0': {'gcv_gamma': 1.0, 'steady': False},
    'gcv-1.4': {'steady': False},
    'knots-10ms': {'knot_spacing': 0.01, 'steady': False},
    'steady': {},
}
#: Weight of the tracking problem's control regularisation (its ureg feature) against the
#: samples' chi^2, chosen on training seeds 0-2 (see the module docstring).
TRACKING_WEIGHT = 1000.0
#: Smallest position noise (rad) the tracking problem weights a sample by (noise-free
#: streams would otherwise get infinite weights).
TRACKING_NOISE_FLOOR = 1e-5
#: Knots at rest put before the motion (s): the tracking problem starts there, standing.
TRACKING_PREROLL_S = 0.1


def knot_positions(times: np.ndarray, q: np.ndarray, knots: np.ndarray, sigma: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Positions at the knots from the samples near each, and their standard deviations.

    At each knot a quadratic in time (a line with only two sample times) is fitted by least
    squares to the samples within max(dt, 1.5 sample periods) of it; its value at the knot
    has variance sigma^2 [(X^T X)^-1]_00. A quadratic, not a line: a line's curvature bias
    alternates from knot to knot where knots and samples interleave (50 Hz samples, 100 Hz
    knots), and a feasible trajectory following it has accelerations of that pattern.
    A knot with fewer than two distinct sample times near it gets none (inf).

    Returns:
        ((N, n) positions, (N, n) standard deviations).
    """
    dt = float(knots[1] - knots[0])
    steps = np.diff(times)
    half = max(dt, 1.5 * float(np.median(steps[steps > 0])))
    pos = np.zeros((knots.size, q.shape[1]))
    std = np.full((knots.size, q.shape[1]), np.inf)
    lo = np.searchsorted(times, knots - half, side='left')
    hi = np.searchsorted(times, knots + half, side='right')
    for k in range(knots.size):
        d = (times[lo[k]:hi[k]] - knots[k]) / half
        distinct = np.unique(d).size
        if distinct < 2:
            continue
        design = np.vander(d, min(distinct, 3), increasing=True)
        inverse = np.linalg.inv(design.T @ design)
        pos[k] = (inverse @ design.T @ q[lo[k]:hi[k]])[0]
        std[k] = sigma * np.sqrt(inverse[0, 0])
    return pos, std


def tracking_estimate(times: np.ndarray, q: np.ndarray, model, *, start: float, horizon: int,
                      dt: float, weight: float = TRACKING_WEIGHT, init: Trajectory | None = None,
                      noise: np.ndarray | None = None, max_iter: int = 10,
                      tol: float = 1e-6) -> tuple[Trajectory, dict]:
    """Return the dynamically feasible trajectory closest to the samples (Crocoddyl).

    Knots start + k dt, k = -P..horizon: P knots (TRACKING_PREROLL_S) of the rest before
    the motion, from x_-P = (the mean of the samples at that knot, v = 0). Cost of knot k:
    0.5 sum_j ((q_kj - p_kj) / s_kj)^2 with p, s of knot_positions (sigma: ``noise``, or
    recording.position_noise of the samples, at least TRACKING_NOISE_FLOOR), plus
    weight * 0.5 ||u_k - g(q_k)||^2 dt on the running knots: 0.5 chi^2 + weight * ureg.
    Dynamics: the robot's free forward dynamics, full actuation, Euler steps of dt, as the
    task's problems have them; solved by mim_solvers SQP from ``init`` on the motion's
    knots (the spline estimate) and standing still before it. Stamps go through
    recording.steady_clock first, as the default estimator's do.

    Returns:
        (the trajectory on knots 0..horizon, {'iter', 'converged', 'solve_s'}).
    """
    times, q = recording.validate_samples(times, q, sort=True)[:2]
    clock = recording.steady_clock(times)
    if clock is not None:
        times = clock[0]
    sigma = np.maximum(recording.position_noise(q) if noise is None else noise,
                       TRACKING_NOISE_FLOOR)
    pre = int(min(TRACKING_PREROLL_S, start - times[0]) / dt + 1e-9)
    knots = start + dt * np.arange(-pre, horizon + 1)
    ref, std = knot_positions(times, q, knots, sigma)
    state = crocoddyl.StateMultibody(model)
    actuation = crocoddyl.ActuationModelFull(state)
    nu = actuation.nu
    n = model.nv
    data = model.createData()
    first = q[times <= knots[0] + dt / 2]
    q0 = (first if first.shape[0] else q[:1]).mean(axis=0)
    x0 = np.concatenate([q0, np.zeros(n)])
    ureg = crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControlGrav(state, nu))
    models = []
    for k in range(knots.size):
        terminal = k == knots.size - 1
        costs = crocoddyl.CostModelSum(state, nu)
        if np.isfinite(std[k]).all():
            # 0.5 sum_j ((q_j - ref_j) / std_j)^2, not scaled by dt (running costs are).
            act = crocoddyl.ActivationModelWeightedQuad(np.concatenate(
                [1.0 / std[k] ** 2, np.zeros(n)]) * (1.0 if terminal else 1.0 / dt))
            res = crocoddyl.ResidualModelState(
                state, np.concatenate([ref[k], np.zeros(n)]), nu)
            costs.addCost('samples', crocoddyl.CostModelResidual(state, act, res), 1.0)
        if not terminal:
            costs.addCost('ureg', ureg, weight)
        diff = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs)
        models.append(crocoddyl.IntegratedActionModelEuler(diff, 0.0 if terminal else dt))
    problem = crocoddyl.ShootingProblem(x0, models[:-1], models[-1])
    still_u = pin.computeGeneralizedGravity(model, data, q0).copy()
    xs = [x0] * pre + ([] if init is None else list(init.xs))
    us = [still_u] * pre + ([] if init is None else list(init.us))
    xs += [x0] * (knots.size - len(xs))
    us += [still_u] * (knots.size - 1 - len(us))
    xs[0] = x0
    solver = mim_solvers.SolverSQP(problem)
    solver.termination_tolerance = tol
    built = time.perf_counter()
    converged = bool(solver.solve(xs, us, max_iter, False))
    traj = Trajectory(xs=np.array(solver.xs)[pre:], us=np.array(solver.us)[pre:], dt=dt)
    return traj, {'iter': int(solver.iter), 'converged': converged,
                  'solve_s': time.perf_counter() - built}


def old_rule_motions(stamps: np.ndarray, q: np.ndarray) -> int:
    """Count the motions the previous segmenter cut: speed from sample-to-sample steps."""
    state, still_since, count, last = 'settling', None, 0, None
    for t, x in zip(stamps, q):
        if last is not None and t <= last[0]:
            continue                                # it rejected backwards stamps
        moving = last is not None and np.abs(x - last[1]).max() / (t - last[0]) > THRESHOLD
        last = (t, x)
        if moving:
            still_since = None
            state = 'moving' if state == 'armed' else state
            continue
        still_since = t if still_since is None else still_since
        if t - still_since >= STILL_TIME:
            count += state == 'moving'
            state = 'armed'
    return count


def in_order(stamps: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the samples the previous recorder kept: each stamp after the one before."""
    keep, last = [], -np.inf
    for k, t in enumerate(stamps):
        if t > last:
            keep.append(k)
            last = t
    return stamps[keep], q[keep]


def cut(stamps: np.ndarray, q: np.ndarray) -> list[recording.Samples]:
    """Motions the recorder's segmenter cuts from samples in arrival order."""
    order = recording.StampOrder(0.01)
    seg = recording.MotionSegmenter(velocity_threshold=THRESHOLD, still_time=STILL_TIME,
                                    max_gap=0.1)
    found = []
    for t, x in zip(stamps, q):
        for s, y in order.push(float(t), x) or ():
            out = seg.update(s, y)
            if out is not None:
                found.append(out)
    return found


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--rates', type=float, nargs='+', default=[50, 100, 250, 500, 1000])
    parser.add_argument('--jitters', type=float, nargs='+', default=[0, 1, 2],
                        help='stamp jitter std (ms)')
    parser.add_argument('--noises', type=float, nargs='+', default=[0, 5e-5, 2e-4])
    parser.add_argument('--seeds', type=int, nargs='+', default=[100, 101])
    parser.add_argument('--variants', nargs='+',
                        default=['optimal', 'time_warped', 'smoothed', 'detoured'])
    parser.add_argument('--with-tracking', action='store_true',
                        help="add the Crocoddyl tracking problem's column ('tracking')")
    parser.add_argument('--tracking-weights', type=float, nargs='+',
                        default=[TRACKING_WEIGHT],
                        help='its control regularisation weights (one column each)')
    args = parser.parse_args(argv)
    tracking = {}
    if args.with_tracking:
        tracking = ({'tracking': args.tracking_weights[0]} if len(args.tracking_weights) == 1
                    else {f'track-{w:g}': w for w in args.tracking_weights})
    columns = list(ESTIMATORS) + list(tracking)
    task = get_task('kuka')
    names = task.robot.joint_names
    truths = {(v, s): takes.expert_take(task, variant=v, rng=np.random.default_rng(s))
              for v in args.variants for s in args.seeds}
    print(f'{len(truths)} takes per cell ({", ".join(args.variants)} x seeds '
          f'{args.seeds}); 5 % dropped, 2 % repeated, positions only')
    head = f'{"rate":>5} {"jit ms":>6} {"noise":>7} | ' + ' '.join(
        f'{e:>11}' for e in columns) + ' | cut new / old'
    print(head)
    print('-' * len(head))
    worst = dict.fromkeys(columns, 0.0)
    seconds = {e: [] for e in columns}
    iterations = {e: [] for e in tracking}
    total = cut_new = cut_old = 0
    for rate in args.rates:
        for jitter in args.jitters:
            for noise in args.noises:
                errors = {e: [] for e in columns}
                new = old = 0
                for (variant, seed), truth in truths.items():
                    rng = np.random.default_rng(seed * 1000 + int(rate))
                    spec = takes.StreamSpec(rate_hz=rate, jitter_s=jitter * 1e-3,
                                            noise_rad=noise, drop_fraction=0.05,
                                            duplicate_fraction=0.02)
                    t_start = 100.0
                    stamps, q = takes.to_arrays(takes.sample_stream(
                        truth, names, spec, rng, t_start=t_start), names)
                    old += old_rule_motions(stamps, q) == 1
                    motions = cut(stamps, q)
                    if len(motions) != 1:
                        for e in columns:
                            errors[e].append(np.inf)
                        continue
                    new += 1
                    m = motions[0]
                    ref = recording.estimate_trajectory(
                        m.times, m.q, dt=DT, model=task.model, span=m.span,
                        motion_threshold=THRESHOLD)
                    span = (ref.start, ref.start + ref.trajectory.horizon * DT)
                    true = takes.truth_trajectory(truth, task.model, t0=ref.start - t_start,
                                                  dt=DT, horizon=ref.trajectory.horizon)
                    for e, options in ESTIMATORS.items():
                        times, pos = (in_order(m.times, m.q) if e == 'interpolate'
                                      else (m.times, m.q))
                        t0 = time.perf_counter()
                        try:
                            est = recording.estimate_trajectory(
                                times, pos, dt=DT, model=task.model, span=span, **options)
                        except InvalidDemonstrationError:
                            errors[e].append(np.inf)
                            continue
                        seconds[e].append(time.perf_counter() - t0)
                        errors[e].append(takes.feature_error(task, est.trajectory, true).worst)
                    for e, weight in tracking.items():
                        t0 = time.perf_counter()
                        est, info = tracking_estimate(
                            m.times, m.q, task.model, start=ref.start,
                            horizon=ref.trajectory.horizon, dt=DT, weight=weight,
                            init=ref.trajectory)
                        seconds[e].append(time.perf_counter() - t0)
                        iterations[e].append((info['iter'], info['converged']))
                        errors[e].append(takes.feature_error(task, est, true).worst)
                total += len(truths)
                cut_new += new
                cut_old += old
                cells = []
                for e in columns:
                    value = max(errors[e])
                    worst[e] = max(worst[e], value)
                    cells.append(f'{value:11.3f}' if value < 1e3 else f'{value:11.2e}')
                print(f'{rate:5.0f} {jitter:6.1f} {noise:7.0e} | ' + ' '.join(cells)
                      + f' | {new:3d} / {old:3d} of {len(truths)}')
    print('-' * len(head))
    print(f'{"worst":>21} | ' + ' '.join(
        f'{worst[e]:11.3f}' if worst[e] < 1e3 else f'{worst[e]:11.2e}' for e in columns))
    print(f'{"median estimate (ms)":>21} | ' + ' '.join(
        f'{1e3 * float(np.median(seconds[e])):11.1f}' for e in columns))
    for e in tracking:
        its = [i for i, _ in iterations[e]]
        print(f'{e}: SQP iterations median {np.median(its):.0f}, max {max(its)}; '
              f'{sum(c for _, c in iterations[e])}/{len(its)} converged (tol 1e-6)')
    print(f'one motion cut: new segmenter {cut_new}/{total}, old rule {cut_old}/{total}')
    ok = worst['steady'] < 0.10 and cut_new == total
    print(f'target (every take cut, every feature within 10 % with the default): '
          f'{"met" if ok else "NOT met"}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
