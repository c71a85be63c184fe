"""The teaching loop, end to end: `make demo` (also `moirl demo`).

Starts sim_node, an expert mpc_node (hidden expert weights), demo_recorder, irl_node and a bag
recorder as separate processes on localhost. The expert drives the simulated arm while the
recorder records; that recording is the demonstration. The IRL node learns from it; then the
simulation starts again from the same configuration and a learner mpc_node executes the task
with the learned weights. Prints a summary and writes ``runs/<timestamp>/`` (``runs/latest``
points to the newest that finished): summary.json, teaching_demo.png, scene.png, the bag, every
process's log.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import os
import pathlib
import signal
import statistics
import subprocess
import sys
import threading
import time

from moirl_ros.argtypes import positive_float
from moirl_ros.output import write_json
from moirl_ros.ros_domain import UDP_LOOPBACK_PROFILE, use_local_domain, use_udp_loopback
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
BIN = pathlib.Path(sys.executable).parent
#: Topics the experiment bag records.
BAG_TOPICS = ('/joint_states', '/effort_controller/commands', '/moirl/scene',
              '/moirl/demonstration', '/moirl/weights', '/moirl/irl_status',
              '/moirl/planned_trajectory')


#: Log lines saying the one take of the demo will not be learned from: (process, text).
TAKE_REJECTED = (('recorder', 'demonstration rejected'), ('recorder', 'motion not recorded'),
                 ('recorder', 'recording discarded'), ('irl', 'rejected:'))


class DemoError(RuntimeError):
    """A stage of the teaching demo failed; the message names it.

    Attributes:
        status: the exit status for it: 2 when a node refused its input (it exited 2), else 1.
    """

    def __init__(self, message: str, *, status: int = 1):
        super().__init__(message)
        self.status = status


def _last_line(path: pathlib.Path) -> str:
    """Return the last non-empty line of a log ('' if none): a node's one-line error."""
    try:
        lines = path.read_text(errors='replace').splitlines()
    except OSError:
        return ''
    return next((line for line in reversed(lines) if line.strip()), '')


def _log(t0: float, text: str) -> None:
    print(f'[{time.monotonic() - t0:6.1f} s] {text}', flush=True)


class Processes:
    """Child processes of the demo; all get SIGINT (then SIGKILL) when the demo ends."""

    def __init__(self, log_dir: pathlib.Path):
        self.log_dir = log_dir
        self.running: dict[str, subprocess.Popen] = {}

    def start(self, name: str, executable: str, *args: str) -> subprocess.Popen:
        log = open(self.log_dir / f'{name}.log', 'a')  # a restarted process (sim) adds to its log
        argv = [str(BIN / executable), *args]
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)  # our Ctrl-C handler stops them
        log.close()
        self.running[name] = proc
        return proc

    def check(self) -> None:
        for name, proc in self.running.items():
            if proc.poll() is not None:
                log = self.log_dir / (name + '.log')
                # Status 2: the node refused its input and said why in its last line.
                said = _last_line(log) if proc.returncode == 2 else ''
                raise DemoError(f'{name} exited with code {proc.returncode}'
                                + (f': {said}' if said else '') + f'; see {log}',
                                status=2 if proc.returncode == 2 else 1)

    def logged(self, name: str, text: str) -> bool:
        """Return whether a line of process ``name``'s log holds ``text``."""
        path = self.log_dir / f'{name}.log'
        return path.exists() and text in path.read_text(errors='replace')

    def check_logs(self, fails: tuple[tuple[str, str], ...], *, what: str) -> None:
        """Raise DemoError naming the first line of a log that says ``what`` will not come.

        Args:
            fails: (process name, text) pairs: a line of that process's log containing the
                text.
            what: what the demo waits for.
        """
        for name, text in fails:
            path = self.log_dir / f'{name}.log'
            if not path.exists():
                continue
            line = next((line.strip() for line in path.read_text(errors='replace').splitlines()
                         if text in line), None)
            if line is not None:
                raise DemoError(f'while waiting for {what}, {name} logged: {line} (so the take '
                                f"will not be learned from; see {path}. Check the demo's "
                                '--mpc-param values; with none, a busy machine may have '
                                'slowed the expert: run the demo again)')

    def stop(self, name: str, *, timeout: float = 10.0) -> int:
        proc = self.running.pop(name)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return proc.returncode

    def stop_all(self) -> None:
        for name in reversed(list(self.running)):
            self.stop(name)


class Observer:
    """The demo's own rclpy node: watches the topics the summary needs."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        from moirl_msgs.msg import CostWeights, Demonstration, IrlStatus, Scene
        from moirl_ros.nodes.qos import DEMONSTRATION_QOS, LATCHED, STATUS_QOS

        rclpy.init(args=[])
        self.node = rclpy.create_node('teaching_demo')
        self.lock = threading.Lock()
        self.scene = None
        self.demonstrations: list = []
        self.status: list = []
        self.weights = None
        self.joint_states: list = []
        self.recording = False
        self.first_command_time: float | None = None
        self.joint_state_count = 0
        # Arrival times (monotonic, in the callbacks): the first-weights latency.
        self.demonstration_time: float | None = None
        self.weights_time: float | None = None
        self.diagnostics: list[dict] = []
        n = self.node
        n.create_subscription(Scene, '/moirl/scene', self._set('scene'), LATCHED)
        n.create_subscription(Demonstration, '/moirl/demonstration', self._on_demonstration,
                              DEMONSTRATION_QOS)
        n.create_subscription(IrlStatus, '/moirl/irl_status',
                              lambda m: self._append(self.status, m), STATUS_QOS)
        n.create_subscription(CostWeights, '/moirl/weights', self._on_weights, LATCHED)
        n.create_subscription(JointState, '/joint_states', self._on_joint_state, 100)
        n.create_subscription(Float64MultiArray, '/effort_controller/commands',
                              self._on_command, 10)
        n.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(n)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        import rclpy
        while rclpy.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 -- shutdown races end the loop
                break

    def _set(self, attr):
        def callback(msg):
            with self.lock:
                setattr(self, attr, msg)
        return callback

    def _append(self, items, msg):
        with self.lock:
            items.append(msg)

    def _on_demonstration(self, msg):
        with self.lock:
            self.demonstrations.append(msg)
            if self.demonstration_time is None:
                self.demonstration_time = time.monotonic()

    def _on_weights(self, msg):
        with self.lock:
            self.weights = msg
            if self.weights_time is None and self.demonstration_time is not None:
                self.weights_time = time.monotonic()

    def subscribed(self, node_name: str, *topics: str) -> bool:
        """Whether ``node_name`` subscribes to every one of ``topics`` (ROS graph)."""
        return all(any(info.node_name == node_name
                       for info in self.node.get_subscriptions_info_by_topic(topic))
                   for topic in topics)

    def _on_joint_state(self, msg):
        self.joint_state_count += 1
        # Everything the new simulation did; _summary cuts it where the arm starts to move.
        # (Not from the learner's first command seen here: discovering its new publisher can
        # take a second, and the arm was then already near the goal.)
        if self.recording:
            t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            with self.lock:
                self.joint_states.append((t, np.array(msg.position), np.array(msg.velocity),
                                          np.array(msg.effort)))

    def _on_command(self, msg):
        if self.recording and self.first_command_time is None:
            self.first_command_time = time.monotonic()

    def _on_diagnostics(self, msg):
        for status in msg.status:
            if status.name.startswith('learner_mpc'):
                values = {kv.key: float(kv.value) for kv in status.values}
                if values:
                    with self.lock:
                        self.diagnostics.append(values)

    def wait(self, predicate, *, timeout: float, what: str, processes: Processes,
             fails: tuple[tuple[str, str], ...] = ()) -> None:
        """Wait for predicate.

        ``fails``: (process, log text) pairs that end the wait at once (e.g. the take
        rejected: what is waited for will not come).
        """
        deadline = time.monotonic() + timeout
        checked = 0.0
        while True:
            with self.lock:
                if predicate():
                    return
            processes.check()
            if fails and time.monotonic() - checked > 0.5:
                checked = time.monotonic()
                processes.check_logs(fails, what=what)
            if time.monotonic() > deadline:
                raise DemoError(f'timed out after {timeout:.0f} s waiting for {what}')
            time.sleep(0.02)

    def close(self):
        import rclpy
        self.node.destroy_node()
        rclpy.try_shutdown()
        self.thread.join(timeout=2.0)


def new_run_dir(base: pathlib.Path) -> pathlib.Path:
    """Make and return base/<time>/ (with logs/), a fresh one for each run."""
    stamp = datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
    run = base / stamp
    suffix = 1
    while run.exists():
        run = base / f'{stamp}-{suffix}'
        suffix += 1
    (run / 'logs').mkdir(parents=True)
    return run


def _point_latest_at(run: pathlib.Path) -> None:
    """Make <runs>/latest point at ``run`` (atomically), once the run has succeeded.

    A failed run keeps its directory (its logs say why) but not the link: README's by-hand
    loop reads runs/latest/expert_weights.yaml.
    """
    base = run.parent
    tmp = base / f'.latest-{os.getpid()}'
    tmp.unlink(missing_ok=True)
    tmp.symlink_to(run.name)
    os.replace(tmp, base / 'latest')


def check_arguments(*, scene_file: pathlib.Path, runs_dir: pathlib.Path,
                    mpc_params: tuple[str, ...]):
    """Refuse what would fail only after the nodes have started, naming it.

    Returns:
        The KukaTask of the scene file (the experimenter's view: the expert's weights known),
        for :func:`run`.

    Raises:
        MoirlError: the scene file cannot be read, is no Kuka task scene or names a robot
            sim_node cannot simulate; an --mpc-param is not NAME:=VALUE or names no parameter
            of mpc_node.
        OSError: the runs directory cannot be created.
    """
    import difflib

    from moirl_ros.core.errors import InvalidOptionsError
    from moirl_ros.core.tasks import get_task
    from moirl_ros.nodes.mpc_node import PARAMETERS

    for param in mpc_params:
        name, sep, _ = param.partition(':=')
        if not sep or not name:
            raise InvalidOptionsError(f'--mpc-param takes NAME:=VALUE, got {param!r}')
        if name not in PARAMETERS and name != 'use_sim_time':
            close = difflib.get_close_matches(name, list(PARAMETERS), n=1)
            raise InvalidOptionsError(
                f'--mpc-param {param}: mpc_node has no parameter {name!r}'
                + (f' (did you mean {close[0]}?)' if close else ''))
    task = get_task('kuka', scene=str(scene_file))
    task.robot.mjcf()    # NotImplementedError for an arm without a MuJoCo model
    runs_dir.mkdir(parents=True, exist_ok=True)
    return task


def executed_motion(task, joint_states, *, dt: float):
    """Return the observed motion from the last still sample before the arm moves, on dt knots.

    Args:
        task: the task (its robot model fills efforts a sample lacks, by inverse dynamics).
        joint_states: (stamp s, q (n,), v (n,), effort (n,)) samples in arrival order.
        dt: knot spacing of the result.

    The start is the demo recorder's rule and threshold for a demonstration, so an execution
    and a demonstration are cut alike.
    """
    from moirl_ros.core.recording import samples_to_trajectory
    from moirl_ros.nodes.demo_recorder import PARAMETERS as RECORDER_PARAMETERS

    times, q, v, tau = (np.array(column) for column in zip(*joint_states))
    moving = np.flatnonzero(np.abs(v).max(axis=1) > RECORDER_PARAMETERS['velocity_threshold'][0])
    start = max(int(moving[0]) - 1, 0) if moving.size else 0
    # The simulator's exact log: interpolated, as the cut above is of exact velocities.
    return samples_to_trajectory(times[start:], q[start:], v[start:], tau[start:], dt=dt,
                                 model=task.model, estimator='interpolate')


def mpc_rate_hz(windows: list[dict]) -> float | None:
    """Solves per second over mpc_node's /diagnostics windows, each over its own length."""
    windows = [w for w in windows if w.get('rate_hz', 0) > 0]
    seconds = sum(w['solves'] / w['rate_hz'] for w in windows)
    return sum(w['solves'] for w in windows) / seconds if seconds else None


def _summary(task, demo, joint_states, status, diagnostics) -> tuple[dict, dict]:
    """Return the figures of the run (and the arrays the figure needs).

    demo is the demonstration's Trajectory.
    """
    from moirl_ros.core.irl.metrics import cost_ratio, feature_distance

    executed_all = executed_motion(task, joint_states, dt=demo.dt)
    horizon = min(demo.horizon, executed_all.horizon)
    cut = type(demo)(xs=executed_all.xs[:horizon + 1], us=executed_all.us[:horizon], dt=demo.dt)
    demo_cut = type(demo)(xs=demo.xs[:horizon + 1], us=demo.us[:horizon], dt=demo.dt)
    ocp = task.make_ocp(x0=demo.xs[0], horizon=horizon)
    phi_demo, phi_exec = ocp.features(demo_cut), ocp.features(cut)
    w_star = task.expert_weights
    solves = [d['median_solve_ms'] for d in diagnostics if 'median_solve_ms' in d]
    summary = {
        'demo_duration_s': demo.horizon * demo.dt,
        'irl_iterations': max((s.iteration for s in status), default=0),
        'irl_wall_time_s': float(sum(s.wall_time_s for s in status)),
        'cost_ratio': cost_ratio(ocp, w_star, cut, demo_cut),
        'feature_distance': feature_distance(phi_demo, phi_exec),
        'goal_distance': task.goal_distance(executed_all),
        'collisions': int(task.collisions(executed_all)),
        'mpc_median_solve_ms': statistics.median(solves) if solves else None,
        'mpc_rate_hz': mpc_rate_hz(diagnostics),
        'demonstration_goal_distance': task.goal_distance(demo),
        'demonstration_collisions': int(task.collisions(demo)),
        'cost_demonstration': float(w_star @ phi_demo),
        'cost_executed': float(w_star @ phi_exec),
    }
    arrays = {'demo_ee': task.ee_positions(demo), 'exec_ee': task.ee_positions(executed_all),
              'demo_xs': demo.xs, 'demo_us': demo.us, 'exec_xs': executed_all.xs,
              'exec_us': executed_all.us, 'dt': demo.dt, 'phi_demo': phi_demo,
              'phi_exec': phi_exec, 'expert_weights': w_star,
              'feature_names': np.array(ocp.feature_names)}
    return summary, arrays


#: Path colours of the demo's pictures (RGBA): the demonstration green, the execution blue
#: (sim_bridge.mujoco_sim.PATH_COLOURS[2] and [1]).
DEMO_COLOUR = (0.1, 0.7, 0.2, 1.0)
EXECUTED_COLOUR = (0.1, 0.4, 0.95, 1.0)


def demonstration_warning(task, demo) -> str | None:
    """Return what to tell the user about a demonstration that collides (None if it does not).

    The learner reproduces what it is shown, so its results are read in that light.
    """
    hits = task.collisions(demo)
    if not hits:
        return None
    return (f'WARNING: the demonstration collides with a box in {hits} knots; the learner '
            'is taught that (see logs/expert.log and logs/sim.log)')


def render_scene(path: pathlib.Path, task, arrays) -> None:
    """Render a MuJoCo picture of the scene.

    The arm where the learner ended, the demonstrated and the executed end-effector paths.
    Raises RenderError without an OpenGL backend.
    """
    from moirl_ros import plots

    plots.render_task_paths(
        path, task, arrays['exec_xs'][-1, :task.nq],
        {'demonstration (expert)': arrays['demo_ee'], 'executed (learned)': arrays['exec_ee']},
        colours=[DEMO_COLOUR, EXECUTED_COLOUR],
        title=f'{task.name}: the learner at the end of its run')


def run(*, task, scene_file: pathlib.Path, runs_dir: pathlib.Path, execute_s: float,
        record_bag: bool, mpc_params: tuple[str, ...] = ()) -> dict:
    """Run the teaching loop once; returns the summary (also in summary.json).

    Args:
        task: the KukaTask of ``scene_file`` (:func:`check_arguments` returns it).
        scene_file: the scene file sim_node simulates.
        mpc_params: 'name:=value' parameters given to both mpc_nodes (expert and learner).
    """
    from moirl_ros import conversions, plots
    from moirl_ros.core.errors import RenderError
    from moirl_ros.core.weights import save_weights_file

    t0 = time.monotonic()
    run_dir = new_run_dir(runs_dir)
    _log(t0, f'run directory {run_dir}')
    expert_file = run_dir / 'expert_weights.yaml'
    save_weights_file(expert_file, task.feature_names, task.expert_weights)
    processes = Processes(run_dir / 'logs')
    observer = Observer()
    ros = ['--ros-args', '--log-level', 'info']
    mpc_ros = [*ros, *(a for p in mpc_params for a in ('-p', p))]
    try:
        sim_args = (*ros, '-p', f'scene_file:={scene_file}')
        processes.start('sim', 'sim_node', *sim_args)
        processes.start('irl', 'irl_node', *ros, '-p', f'state_dir:={run_dir / "irl_state"}')
        processes.start('recorder', 'demo_recorder', *ros, '-p', 'mode:=auto',
                        '-p', 'max_demonstrations:=1',
                        *(('-p', f'bag_path:={run_dir / "demonstrations_bag"}')
                          if record_bag else ()))
        if record_bag:
            processes.start('bag', 'moirl', 'record', str(run_dir / 'experiment_bag'),
                            '--topics', *BAG_TOPICS)
        observer.wait(lambda: observer.scene is not None, timeout=30, what='the scene',
                      processes=processes)
        # The recorder segments still-move-still: it must have seen the arm still before the
        # expert moves (a count of joint states the demo saw could precede the recorder's
        # match with the simulator: the take was then missed).
        from moirl_ros.nodes.demo_recorder import READY as RECORDER_READY
        observer.wait(lambda: processes.logged('recorder', RECORDER_READY), timeout=30,
                      what='the recorder to see the arm at rest', processes=processes)
        _log(t0, 'simulation up; the expert demonstrates')
        processes.start('expert', 'mpc_node', *mpc_ros, '-r', '__node:=expert_mpc',
                        '-p', f'weights_file:={expert_file}', '-p', 'listen_weights:=false')
        observer.wait(lambda: observer.demonstrations, timeout=45, what='a demonstration',
                      processes=processes, fails=TAKE_REJECTED)
        demo_msg = observer.demonstrations[0]
        _log(t0, f'demonstration {demo_msg.id!r}: {len(demo_msg.trajectory.points)} knots')
        demo, _, _ = conversions.demonstration_from_msg(demo_msg)
        warning = demonstration_warning(task, demo)
        if warning:
            _log(t0, warning)
        processes.stop('expert')
        # The recorder stays: with max_demonstrations 1 it records nothing more (the learner's
        # own motion must not become a demonstration), and its latched demonstration guides
        # the learner MPC's first plan.
        observer.wait(lambda: observer.weights is not None, timeout=30,
                      what='the first learned weights', processes=processes,
                      fails=TAKE_REJECTED)
        first_weights_s = observer.weights_time - observer.demonstration_time
        _log(t0, f'first weights {first_weights_s:.2f} s after the demonstration')
        observer.wait(lambda: observer.status and observer.status[-1].finished, timeout=60,
                      what='MO-IRL to finish', processes=processes)
        last = observer.status[-1]
        _log(t0, f'MO-IRL finished after {last.iteration} iterations: {last.message}')
        processes.stop('sim')  # start again from the same configuration
        observer.scene = None
        processes.start('sim', 'sim_node', *sim_args)
        observer.wait(lambda: observer.scene is not None, timeout=30, what='the new simulation',
                      processes=processes)
        observer.joint_states.clear()
        observer.recording = True
        processes.start('learner', 'mpc_node', *mpc_ros, '-r', '__node:=learner_mpc')
        observer.wait(lambda: observer.first_command_time is not None, timeout=30,
                      what='the learner MPC to command', processes=processes)
        _log(t0, 'learner executes the task with the learned weights')
        observer.wait(lambda: time.monotonic() - observer.first_command_time > execute_s,
                      timeout=execute_s + 10, what='the execution', processes=processes)
        observer.recording = False
        processes.stop('learner')
        with observer.lock:
            samples = list(observer.joint_states)
            status = list(observer.status)
            diagnostics = list(observer.diagnostics)
        summary, arrays = _summary(task, demo, samples, status, diagnostics)
        summary['first_weights_after_demo_s'] = first_weights_s
        plots.plot_teaching_demo(run_dir / 'teaching_demo.png', task, status, arrays,
                                 colours=(DEMO_COLOUR, EXECUTED_COLOUR))
        try:
            render_scene(run_dir / 'scene.png', task, arrays)
        except RenderError as exc:   # the figures and the bag are worth keeping without it
            _log(t0, f'no scene.png: {exc}')
        np.savez(run_dir / 'trajectories.npz', **arrays)
    finally:
        processes.stop_all()
        observer.close()
    summary['wall_time_s'] = time.monotonic() - t0
    summary['run_dir'] = str(run_dir)
    write_json(run_dir / 'summary.json', summary)
    _point_latest_at(run_dir)
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='moirl demo', description=__doc__.splitlines()[0])
    parser.add_argument('--scene', type=pathlib.Path, default=ROOT / 'config' / 'kuka.yaml',
                        help="sim_node's scene file, with the expert's hidden weights "
                        '(default config/kuka.yaml)')
    parser.add_argument('--runs', type=pathlib.Path, default=pathlib.Path('runs'),
                        help='where runs/<time>/ and the runs/latest link go (default runs)')
    parser.add_argument('--execute-s', type=positive_float, default=2.5,
                        help='how long the learner executes (s, default 2.5)')
    parser.add_argument('--no-bag', action='store_true',
                        help='record no bag (neither demonstrations_bag nor experiment_bag)')
    parser.add_argument('--mpc-param', action='append', default=[], metavar='NAME:=VALUE',
                        help='a parameter of both mpc_nodes, e.g. knots:=40 (repeatable)')
    parser.add_argument('--dds-shared-memory', action='store_true',
                        help="keep rmw_fastrtps' own LOCALHOST transports, shared memory among "
                        'them (by default the demo runs Fast DDS on loopback over UDP only: '
                        'with shared memory a torque command blocked an mpc_node for '
                        "0.24-0.34 s in 6 of 31 runs); the user's own DDS settings (RMW, "
                        'profile, transports, static peers, range) are kept either way')
    args = parser.parse_args(argv)
    from moirl_ros.core.errors import MoirlError
    try:
        task = check_arguments(scene_file=args.scene, runs_dir=args.runs,
                               mpc_params=tuple(args.mpc_param))
    except (MoirlError, NotImplementedError) as exc:
        print(f'moirl demo: error: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:
        print(f'moirl demo: error: --runs {args.runs}: {exc.strerror or exc}', file=sys.stderr)
        return 2
    # Before any DDS participant, this process's too (the observer); children inherit it.
    udp = not args.dds_shared_memory and use_udp_loopback()
    # A domain no other run on this machine holds (make test's, a benchmark's), unless the
    # user chose one.
    domain = use_local_domain()
    print(f'ROS_DOMAIN_ID={domain}' + (' (Fast DDS on loopback over UDP only: '
                                       f'{UDP_LOOPBACK_PROFILE.name})' if udp else ''),
          flush=True)
    try:
        summary = run(task=task, scene_file=args.scene.resolve(), runs_dir=args.runs,
                      execute_s=args.execute_s, record_bag=not args.no_bag,
                      mpc_params=tuple(args.mpc_param))
    except KeyboardInterrupt:
        print('interrupted: every process stopped', file=sys.stderr)
        return 130
    except DemoError as exc:
        print(f'moirl demo: {exc}', file=sys.stderr)
        return exc.status
    width = max(len(k) for k in summary)
    print('\nsummary')
    for key, value in summary.items():
        shown = f'{value:.4g}' if isinstance(value, float) else value
        print(f'  {key:<{width}}  {shown}')
    run_dir = pathlib.Path(summary['run_dir'])
    files = sorted(p.name + ('/' if p.is_dir() else '') for p in run_dir.iterdir())
    print(f'\nfiles in {run_dir} ({run_dir.parent / "latest"} points there): '
          f'{", ".join(files)}')
    return 0


if __name__ == '__main__':
    with contextlib.suppress(BrokenPipeError):
        sys.exit(main())
