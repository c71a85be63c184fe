#!/usr/bin/env python3
"""Takes with exact ground truth over real DDS: what demo_recorder and irl_node make of them.

For each cell of the grid (variant x rate x stamp jitter x position noise), a take of the
Kuka task (moirl_ros.core.takes: the expert's path at rest before and after, or a variant
that is no optimum) is sampled as a real sensor would (positions only, the arm's joints
and a gripper joint in a shuffled order in every message, 5 % of the samples dropped) and
published at its real rate as sensor_msgs/JointState on /bench/joint_states, to
demo_recorder (mode auto) and irl_node running as processes. The bench publishes the
Kuka scene on /moirl/scene (transient_local, as sim_node does), waits for the
Demonstration and for learning to end (IrlStatus.finished), scores the result and calls
irl_node's ~/reset before the next cell.

Per cell:
  rec     whether a take was recorded; if not, the recorder's last warning or error of
          the cell is printed below the row (or that it logged nothing).
  t0      how knot 0 of the demonstration was placed on the take's clock: 'stamp' (the
          Demonstration's trajectory.header.stamp, the source-clock time of knot 0) or
          'match' (the recorder stamps its own clock: the offset that best matches the
          knots' positions to the truth, least squares over all knots).
  feat    takes.feature_error: max over the features of |phi_est - phi_true| /
          max(|phi_true|, unit), phi_true
          the features of takes.truth_trajectory on the demonstration's knots (the same RNEA
          discretisation as the recorder), and the feature where it is largest.
          unit: the feature's FeatureOCP.knot_units() where it has one (an obstacle pair:
          one knot at the obstacle surface; the features of every obstacle a take passes far
          from are 0, where any relative error would be infinite and one such knot is what
          starts to matter); else (goal, xreg, ureg, which have no unit) 1 % of the
          feature's value on the expert's demonstration (task.demonstration()): these are
          sums of squares over the whole motion and clearly positive, so the error is
          relative, and the floor only matters for a take that ends on the goal, where a
          terminal goal distance below ~1 mm is no error worth counting.
  ratio   the learned weights' cold rollout (metrics.rollout from the take's state at knot
          0, on the demonstration's horizon) under the expert's hidden weights, over the
          take itself (the truth on the same knots): metrics.cost_ratio.
  goal, coll, lim   that rollout's goal distance (mm), knots in collision, joint-limit
          excess (rad).
  ok      metrics.usable(rollout, ratio, max_cost_ratio=1.05).
  stop    how learning ended, with the iterations: 'test' (MO-IRL's convergence test),
          'cap' (the iteration cap), 'no-step' (no acceptable step), or the first word of
          IrlStatus.message.
With --full-loop, sim_node and mpc_node run too (the whole loop's CPU load; they take the
learned weights and demonstrations as in make demo, the recorder listens to the bench's
topic only), and each cell also prints take end -> first weights and take end -> final
weights (s; take end: the wall time the last moving sample of the take was published, the
weights: their arrival at the bench's node).

The summary line checks issue 19's targets: every cell recorded, feature error < 10 %,
usable with ratio < 1.05; in the full loop, first weights <= 0.3 s and final weights
<= 1.0 s after the take's end (median).

    python bench/bench_takes.py [--rates 100 250 500] [--jitters 0 1 2] [--noises 0 5e-5 2e-4]
        [--variants optimal] [--seed 0] [--full-loop] [--log-dir DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import shutil
import statistics
import sys
import tempfile
import time

from moirl_ros import conversions
from moirl_ros.core import takes
from moirl_ros.core.irl import metrics
from moirl_ros.core.tasks import get_task
from moirl_ros.ros_domain import use_local_domain, use_udp_loopback
from moirl_ros.teaching_demo import DemoError, Observer, Processes, ROOT
import numpy as np
from scipy.optimize import minimize_scalar

JOINT_STATES_TOPIC = '/bench/joint_states'
GRIPPER = 'gripper_finger_joint'
#: The take's source clock runs this far (s) behind the wall clock: a robot's clock that is
#: not the host's, so that a stamp on the recorder's clock is told from one on the source's.
SOURCE_CLOCK_OFFSET_S = 1.0e6
#: Rest sampled before the motion (the recorder arms after still_time, 0.25 s) and after
#: it (it cuts the motion once the arm has been still for still_time).
REST_BEFORE_S = 0.5
REST_AFTER_S = 0.5
#: Targets (issue 19).
FEATURE_ERROR_TARGET = 0.10
RATIO_TARGET = 1.05
FIRST_WEIGHTS_TARGET_S = 0.3
FINAL_WEIGHTS_TARGET_S = 1.0
#: How long (s) to wait for a demonstration after the stream ends, and for learning to end.
DEMONSTRATION_WAIT_S = 3.0
LEARNING_WAIT_S = 120.0
DISCOVERY_WAIT_S = 30.0
RECORDER_FAILS = ('[WARN]', '[ERROR]')
IRL_FAILS = ('rejected', 'failed')


class TakeObserver(Observer):
    """The bench's node: the teaching demo's observer, with the arrival time of every message.

    Also publishes the stream (and the scene) and calls irl_node's ~/reset.
    """

    def __init__(self):
        super().__init__()
        from moirl_msgs.msg import Scene
        from moirl_ros.nodes.qos import LATCHED
        from rclpy.event_handler import PublisherEventCallbacks
        from rclpy.qos import QoSProfile, QoSReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_srvs.srv import Trigger

        self.weights_log: list[tuple[float, object]] = []
        self.demonstration_log: list[tuple[float, object]] = []
        #: Subscriptions the stream's publisher has matched so far (one per recorder run).
        self.stream_matches = 0
        self.joint_pub = self.node.create_publisher(
            JointState, JOINT_STATES_TOPIC,
            QoSProfile(depth=100, reliability=QoSReliabilityPolicy.RELIABLE),
            event_callbacks=PublisherEventCallbacks(matched=self._on_stream_matched))
        self.scene_pub = self.node.create_publisher(Scene, '/moirl/scene', LATCHED)
        self.reset_client = self.node.create_client(Trigger, '/irl_node/reset')

    def _on_stream_matched(self, info):
        with self.lock:
            self.stream_matches = int(info.total_count)

    def _on_weights(self, msg):
        super()._on_weights(msg)
        with self.lock:
            self.weights_log.append((time.monotonic(), msg))

    def _on_demonstration(self, msg):
        super()._on_demonstration(msg)
        with self.lock:
            self.demonstration_log.append((time.monotonic(), msg))

    def publisher_gids(self, topic: str) -> frozenset:
        """Endpoint ids of the topic's publishers, as the ROS graph has them now."""
        return frozenset(bytes(i.endpoint_gid)
                         for i in self.node.get_publishers_info_by_topic(topic))


class LogTail:
    """The lines a process's log gained since the tail was made."""

    def __init__(self, path: pathlib.Path):
        self.path = path
        self.offset = path.stat().st_size if path.exists() else 0

    def lines(self) -> list[str]:
        if not self.path.exists():
            return []
        with open(self.path, errors='replace') as f:
            f.seek(self.offset)
            return [line.strip() for line in f.read().splitlines() if line.strip()]


@dataclasses.dataclass
class Cell:
    """One cell's results (None: not reached)."""

    variant: str
    rate_hz: float
    jitter_s: float
    noise_rad: float
    recorded: bool = False
    note: str = ''
    t0_source: str = ''
    feature_error: float | None = None
    worst_feature: str = ''
    ratio: float | None = None
    goal_mm: float | None = None
    collisions: int | None = None
    limit: float | None = None
    usable: bool = False
    stop: str = ''
    iterations: int | None = None
    first_s: float | None = None
    final_s: float | None = None
    next_matched: int | None = None


def publish_take(observer: TakeObserver, samples, truth, t_start: float,
                 wall_of_source) -> float:
    """Publish samples at their true times; returns when (monotonic) the last moving one went.

    Args:
        samples: the take's StreamSamples, in sending order.
        truth: its GroundTruth (moving for truth times in (0, duration)).
        t_start: source-clock time of the truth's time 0.
        wall_of_source: source-clock time -> monotonic time.
    """
    from sensor_msgs.msg import JointState

    take_end = None
    for s in samples:
        delay = wall_of_source(s.time) - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        msg = JointState(name=list(s.names), position=s.position.tolist(),
                         velocity=s.velocity.tolist(), effort=s.effort.tolist())
        sec = int(s.stamp // 1)
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, int((s.stamp - sec) * 1e9)
        observer.joint_pub.publish(msg)
        if s.time - t_start < truth.duration:
            take_end = time.monotonic()
    return take_end


def knot0_time(demo, stamp: float, truth, t_start: float, span: tuple[float, float],
               n: int) -> tuple[float, str]:
    """Truth time of the demonstration's knot 0, and how it was found ('stamp' or 'match')."""
    if span[0] - 1.0 <= stamp <= span[1] + 1.0:
        return stamp - t_start, 'stamp'
    q = demo.xs[:, :n]
    k = np.arange(q.shape[0]) * demo.dt

    def misfit(t0):
        return float(np.mean((truth.q(t0 + k) - q) ** 2))

    lo, hi = span[0] - t_start, span[1] - t_start - k[-1]
    grid = np.arange(lo, max(hi, lo) + 1e-9, 0.002)
    best = grid[int(np.argmin([misfit(t) for t in grid]))]
    res = minimize_scalar(misfit, bounds=(best - 0.002, best + 0.002), method='bounded',
                          options={'xatol': 1e-6})
    return float(res.x), 'match'


def stopped_how(status) -> str:
    if status.converged:
        return 'test'
    if 'cap' in status.message:
        return 'cap'
    if 'no acceptable step' in status.message:
        return 'no-step'
    return status.message.split(':')[0].split(' ')[0] or '?'


def wait(observer, processes, predicate, *, timeout: float, what: str,
         tails=()) -> str | None:
    """Wait for predicate; returns None, or the first new failure line of a log, or 'timeout'.

    Args:
        tails: (LogTail, texts) pairs: a new line of that log holding one of the texts ends
            the wait.
    """
    deadline = time.monotonic() + timeout
    while True:
        try:
            observer.wait(predicate, timeout=0.25, what=what, processes=processes)
            return None
        except DemoError as exc:
            if 'timed out' not in str(exc):
                raise
        for tail, texts in tails:
            line = next((ln for ln in tail.lines() if any(t in ln for t in texts)), None)
            if line is not None:
                return line
        if time.monotonic() > deadline:
            return 'timeout'


def reset_learner(observer, processes) -> None:
    """Call irl_node's ~/reset and wait until its new publishers are in the graph."""
    from std_srvs.srv import Trigger

    topics = ('/moirl/weights', '/moirl/irl_status')
    before = {t: observer.publisher_gids(t) for t in topics}
    future = observer.reset_client.call_async(Trigger.Request())
    observer.wait(lambda: future.done(), timeout=DISCOVERY_WAIT_S, what="irl_node's ~/reset",
                  processes=processes)
    if not future.result().success:
        raise DemoError(f'irl_node ~/reset: {future.result().message}')
    observer.wait(lambda: all(observer.publisher_gids(t) and not observer.publisher_gids(t)
                              & before[t] for t in topics),
                  timeout=DISCOVERY_WAIT_S, what="irl_node's new publishers",
                  processes=processes)


def launch_recorder(observer, processes, index: int) -> int:
    """Start the demo_recorder of cell ``index`` (log recorder<index>.log).

    A recorder per cell: a take is then recorded as it would be alone, not after the gap of
    the learning before it, nor in a state an earlier cell's stream left. The next cell's
    recorder starts while this cell learns, so its start-up costs no time.

    Returns:
        The stream's match count before it, for :func:`await_recorder`.
    """
    with observer.lock:
        matched = observer.stream_matches
    processes.start(f'recorder{index}', 'demo_recorder', '--ros-args', '--log-level', 'info',
                    '-p', 'mode:=auto', '-p', f'joint_states_topic:={JOINT_STATES_TOPIC}',
                    '-p', f'id_prefix:=bench{index:02d}')
    return matched


def await_recorder(observer, processes, tail: LogTail, matched: int) -> None:
    """Wait until a launched recorder has the scene and has matched the stream."""
    observer.wait(lambda: observer.stream_matches > matched
                  and any('received' in ln for ln in tail.lines()),
                  timeout=DISCOVERY_WAIT_S, what='the recorder to take the scene and stream',
                  processes=processes)


def run_cell(cell: Cell, *, task, truth, observer, processes, log_dir: pathlib.Path,
             seed: int, index: int, matched: int, launch_next: bool) -> Cell:
    """Stream one take, wait for its demonstration and learning, and score them.

    The cell's recorder was launched (``matched``: see :func:`launch_recorder`); it is
    stopped once the take is recorded or not, and with ``launch_next`` the next cell's is
    launched then (not in the full loop: its start-up would load the machine while the
    latencies are measured).
    """
    n = task.model.nq
    tails = {'recorder': LogTail(log_dir / f'recorder{index}.log'),
             'irl': LogTail(log_dir / 'irl.log')}
    tails['recorder'].offset = 0
    await_recorder(observer, processes, tails['recorder'], matched)
    spec = takes.StreamSpec(rate_hz=cell.rate_hz, jitter_s=cell.jitter_s,
                            noise_rad=cell.noise_rad, drop_fraction=0.05,
                            rest_before_s=REST_BEFORE_S, rest_after_s=REST_AFTER_S,
                            extra_joints=(GRIPPER,), shuffle_names=True)
    rng = np.random.default_rng([seed, index])
    mono0 = time.monotonic()
    source0 = time.time() - SOURCE_CLOCK_OFFSET_S
    t_start = source0 + 0.3 + REST_BEFORE_S     # 0.3 s to build the samples
    samples = takes.sample_stream(truth, task.robot.joint_names, spec, rng, t_start=t_start)
    span = (min(s.stamp for s in samples), max(s.stamp for s in samples))
    cell_wall = time.time()
    with observer.lock:
        n_demos = len(observer.demonstration_log)
    take_end = publish_take(observer, samples, truth, t_start,
                            lambda src: mono0 + (src - source0))
    failed = wait(observer, processes, lambda: len(observer.demonstration_log) > n_demos,
                  timeout=DEMONSTRATION_WAIT_S, what='the demonstration',
                  tails=((tails['recorder'], ('[ERROR]',)),))
    lines = [ln for ln in tails['recorder'].lines() if any(t in ln for t in RECORDER_FAILS)]
    processes.stop(f'recorder{index}')
    if launch_next:
        cell.next_matched = launch_recorder(observer, processes, index + 1)
    if failed is not None:
        cell.note = lines[-1] if lines else 'the recorder logged nothing'
        return cell
    cell.recorded = True
    with observer.lock:
        msg = observer.demonstration_log[n_demos][1]
    demo, names, _ = conversions.demonstration_from_msg(msg)
    if list(names) != list(task.robot.joint_names):
        raise DemoError(f'demonstration joints {names} are not the robot order')
    stamp = conversions.time_to_seconds(msg.trajectory.header.stamp)
    t0, cell.t0_source = knot0_time(demo, stamp, truth, t_start, span, n)
    true_traj = takes.truth_trajectory(truth, task.model, t0=t0, dt=demo.dt,
                                       horizon=demo.horizon)
    error = takes.feature_error(task, demo, true_traj)
    cell.feature_error, cell.worst_feature = error.worst, error.worst_name
    ocp = task.make_ocp(x0=true_traj.xs[0], horizon=demo.horizon)

    def finished():
        return any(s.finished and conversions.time_to_seconds(s.header.stamp) >= cell_wall
                   for s in observer.status)

    failed = wait(observer, processes, finished, timeout=LEARNING_WAIT_S,
                  what='learning to end', tails=((tails['irl'], IRL_FAILS),))
    if failed is not None:
        cell.note = f'irl_node: {failed}'
        return cell
    with observer.lock:
        status = next(s for s in observer.status if s.finished
                      and conversions.time_to_seconds(s.header.stamp) >= cell_wall)
        weights = [(t, m) for t, m in observer.weights_log
                   if conversions.time_to_seconds(m.header.stamp) >= cell_wall]
    cell.stop, cell.iterations = stopped_how(status), int(status.iteration)
    if not weights:
        cell.note = f'no weights: {status.message}'
        return cell
    cell.first_s = weights[0][0] - take_end
    cell.final_s = weights[-1][0] - take_end
    by_name = conversions.weights_from_msg(weights[-1][1])
    w = np.array([by_name[f] for f in task.feature_names])
    run = metrics.rollout(task, ocp, w, true_traj.xs[0])
    cell.ratio = metrics.cost_ratio(ocp, task.expert_weights, run.trajectory, true_traj)
    cell.goal_mm, cell.collisions = 1e3 * run.goal_distance, run.collisions
    cell.limit = run.limit_violation
    cell.usable = metrics.usable(run, cell.ratio, max_cost_ratio=RATIO_TARGET)
    return cell


def feature_error_text(err: float | None) -> str:
    """'4.2%' below 10 (1000 %), else '3.96e+03x' (times the scale)."""
    if err is None:
        return '-'
    return f'{100 * err:.1f}%' if err < 10 else f'{err:.3g}x'


def fmt(value, spec: str, width: int) -> str:
    return f'{"-":>{width}}' if value is None else f'{value:{spec}}'.rjust(width)


HEADER = (f'{"variant":11} {"Hz":>4} {"jit ms":>6} {"noise":>7} {"rec":>3} {"t0":>5} '
          f'{"feat":>8} {"worst feature":28} {"ratio":>6} {"goal mm":>7} {"coll":>4} '
          f'{"lim":>5} {"ok":>3} {"stop":>9}')


def row(c: Cell, full_loop: bool) -> str:
    text = (f'{c.variant:11} {c.rate_hz:4.0f} {1e3 * c.jitter_s:6.1f} {c.noise_rad:7.0e} '
            f'{"yes" if c.recorded else "NO":>3} {c.t0_source or "-":>5} '
            f'{feature_error_text(c.feature_error):>8} '
            f'{c.worst_feature.replace("obstacle_iiwa_", "obst_")[:28]:28} '
            f'{fmt(c.ratio, ".3f", 6)} {fmt(c.goal_mm, ".1f", 7)} {fmt(c.collisions, "d", 4)} '
            f'{fmt(c.limit, ".2f", 5)} {"yes" if c.usable else "no":>3} '
            f'{(c.stop + (f" {c.iterations}" if c.iterations is not None else "")):>9}')
    if full_loop:
        text += f' {fmt(c.first_s, ".2f", 6)} {fmt(c.final_s, ".2f", 6)}'
    return text


def summary(cells: list[Cell], full_loop: bool) -> str:
    n = len(cells)
    recorded = sum(c.recorded for c in cells)
    accurate = sum(c.feature_error is not None and c.feature_error < FEATURE_ERROR_TARGET
                   for c in cells)
    usable = sum(c.usable for c in cells)
    ended = [c.stop for c in cells if c.stop]
    ok = recorded == n and accurate == n and usable == n
    text = (f'targets: recorded {recorded}/{n}, feature error < {FEATURE_ERROR_TARGET:.0%} '
            f'{accurate}/{n}, usable with ratio < {RATIO_TARGET} {usable}/{n} '
            f'[{"met" if ok else "NOT met"}]; learning ended ({len(ended)} runs): by its '
            f'test {ended.count("test")}, no acceptable step {ended.count("no-step")}, at the '
            f'cap {ended.count("cap")}')
    if full_loop:
        parts = []
        for what, attr, target in (('first', 'first_s', FIRST_WEIGHTS_TARGET_S),
                                   ('final', 'final_s', FINAL_WEIGHTS_TARGET_S)):
            values = [getattr(c, attr) for c in cells if getattr(c, attr) is not None]
            if values:
                med = statistics.median(values)
                parts.append(f'take end -> {what} weights min {min(values):.2f} s, median '
                             f'{med:.2f} s (target <= {target} s) '
                             f'[{"met" if med <= target else "NOT met"}]')
            else:
                parts.append(f'take end -> {what} weights: none')
        text += '\n' + '; '.join(parts)
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--rates', type=float, nargs='+', default=[100.0, 250.0, 500.0],
                    help='sampling rates (Hz)')
    ap.add_argument('--jitters', type=float, nargs='+', default=[0.0, 1.0, 2.0],
                    help='stamp jitter std (ms)')
    ap.add_argument('--noises', type=float, nargs='+', default=[0.0, 5e-5, 2e-4],
                    help='position noise std (rad)')
    ap.add_argument('--variants', nargs='+', default=['optimal'], choices=takes.VARIANTS)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--full-loop', action='store_true',
                    help='also run sim_node and mpc_node; print the latencies of the weights')
    ap.add_argument('--log-dir', type=pathlib.Path,
                    help="keep the nodes' logs here (default: a temporary directory)")
    args = ap.parse_args(argv)
    use_udp_loopback()
    domain = use_local_domain()
    task = get_task('kuka')
    variant_rng = np.random.default_rng(args.seed)
    truths = {v: takes.expert_take(task, variant=v, rng=variant_rng) for v in args.variants}
    print(f'ROS_DOMAIN_ID={domain}; takes: '
          + ', '.join(f'{v} {t.duration:.2f} s' for v, t in truths.items())
          + f'; positions only, {GRIPPER} added, names shuffled, 5 % dropped, '
          f'{REST_BEFORE_S:g} s at rest before and {REST_AFTER_S:g} s after', flush=True)
    log_dir = args.log_dir or pathlib.Path(tempfile.mkdtemp(prefix='bench_takes_'))
    log_dir.mkdir(parents=True, exist_ok=True)
    processes, observer = Processes(log_dir), TakeObserver()
    ros = ['--ros-args', '--log-level', 'info']
    cells: list[Cell] = []
    started = time.monotonic()
    try:
        if args.full_loop:
            processes.start('sim', 'sim_node', *ros,
                            '-p', f'scene_file:={ROOT / "config" / "kuka.yaml"}')
        else:
            observer.scene_pub.publish(conversions.scene_to_msg(task.scene.without_expert()))
        processes.start('irl', 'irl_node', *ros)
        if args.full_loop:
            processes.start('mpc', 'mpc_node', *ros)
        observer.wait(lambda: observer.subscribed('irl_node', '/moirl/demonstration')
                      and observer.reset_client.service_is_ready()
                      and observer.publisher_gids('/moirl/weights')
                      and observer.publisher_gids('/moirl/irl_status')
                      and (not args.full_loop
                           or observer.subscribed('mpc_node', '/moirl/weights')),
                      timeout=DISCOVERY_WAIT_S, what='the nodes', processes=processes)
        grid = [(v, r, j, z) for v in args.variants for r in args.rates
                for j in args.jitters for z in args.noises]
        matched = None
        print(HEADER + (f' {"first":>6} {"final":>6}' if args.full_loop else ''))
        for index, (variant, rate, jitter, noise) in enumerate(grid):
            if matched is None:
                matched = launch_recorder(observer, processes, index)
            cell = run_cell(Cell(variant, rate, 1e-3 * jitter, noise), task=task,
                            truth=truths[variant], observer=observer, processes=processes,
                            log_dir=log_dir, seed=args.seed, index=index,
                            matched=matched,
                            launch_next=not args.full_loop and index < len(grid) - 1)
            matched = cell.next_matched
            cells.append(cell)
            print(row(cell, args.full_loop), flush=True)
            if cell.note:
                print(f'    {cell.note[:200]}', flush=True)
            reset_learner(observer, processes)
    except DemoError as exc:
        print(f'bench_takes: {exc}; logs in {log_dir}', file=sys.stderr)
        return 1
    finally:
        processes.stop_all()
        observer.close()
        if args.log_dir is None:
            shutil.rmtree(log_dir, ignore_errors=True)
    print(summary(cells, args.full_loop))
    print(f'{len(cells)} cells in {time.monotonic() - started:.0f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
