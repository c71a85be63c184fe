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

Per cell (rate x jitter x noise) it prints the largest feature error over the takes
(takes.feature_error: |phi - phi_true| / max(|phi_true|, floor)), and for the segmentation
how many takes were cut as exactly one motion by the recorder's segmenter ('new') and by the
rule it replaced ('old': speed from sample-to-sample differences). Last, the median time of
one estimate. No DDS: bench/bench_takes.py runs the same takes through the real nodes.

    python bench/bench_estimation.py [--rates 50 100 250 500 1000] [--jitters 0 1 2]
        [--noises 0 5e-5 2e-4] [--seeds 100 101] [--variants optimal time_warped ...]
"""

from __future__ import annotations

import argparse
import time

from moirl_ros.core import recording, takes
from moirl_ros.core.errors import InvalidDemonstrationError
from moirl_ros.core.tasks import get_task
import numpy as np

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
    args = parser.parse_args(argv)
    task = get_task('kuka')
    names = task.robot.joint_names
    truths = {(v, s): takes.expert_take(task, variant=v, rng=np.random.default_rng(s))
              for v in args.variants for s in args.seeds}
    print(f'{len(truths)} takes per cell ({", ".join(args.variants)} x seeds '
          f'{args.seeds}); 5 % dropped, 2 % repeated, positions only')
    head = f'{"rate":>5} {"jit ms":>6} {"noise":>7} | ' + ' '.join(
        f'{e:>11}' for e in ESTIMATORS) + ' | cut new / old'
    print(head)
    print('-' * len(head))
    worst = dict.fromkeys(ESTIMATORS, 0.0)
    seconds = {e: [] for e in ESTIMATORS}
    total = cut_new = cut_old = 0
    for rate in args.rates:
        for jitter in args.jitters:
            for noise in args.noises:
                errors = {e: [] for e in ESTIMATORS}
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
                        for e in ESTIMATORS:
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
                total += len(truths)
                cut_new += new
                cut_old += old
                cells = []
                for e in ESTIMATORS:
                    value = max(errors[e])
                    worst[e] = max(worst[e], value)
                    cells.append(f'{value:11.3f}' if value < 1e3 else f'{value:11.2e}')
                print(f'{rate:5.0f} {jitter:6.1f} {noise:7.0e} | ' + ' '.join(cells)
                      + f' | {new:3d} / {old:3d} of {len(truths)}')
    print('-' * len(head))
    print(f'{"worst":>21} | ' + ' '.join(
        f'{worst[e]:11.3f}' if worst[e] < 1e3 else f'{worst[e]:11.2e}' for e in ESTIMATORS))
    print(f'{"median estimate (ms)":>21} | ' + ' '.join(
        f'{1e3 * float(np.median(seconds[e])):11.1f}' for e in ESTIMATORS))
    print(f'one motion cut: new segmenter {cut_new}/{total}, old rule {cut_old}/{total}')
    ok = worst['steady'] < 0.10 and cut_new == total
    print(f'target (every take cut, every feature within 10 % with the default): '
          f'{"met" if ok else "NOT met"}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
