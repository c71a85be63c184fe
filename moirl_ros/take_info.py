"""What demo_recorder would make of a bag's JointState stream (``moirl take-info BAG``).

The recorder's auto mode is run, without ROS, on the JointState messages of a rosbag2 bag
in their recorded order, with the node's own steps (demo_recorder): a message that fails
:func:`moirl_ros.conversions.joint_state_arrays` or has a zero stamp is rejected, samples are
put in stamp order (:class:`~moirl_ros.core.recording.StampOrder`), fed to the
:class:`~moirl_ros.core.recording.MotionSegmenter`, and each cut motion is estimated with
:func:`~moirl_ros.core.recording.estimate_trajectory`. The result says what the stream
carries (rate, stamp jitter, losses, position noise, the segmenter's noise floor and
threshold), which takes auto mode cuts and the task's features of each, or why a take was
rejected, and, when nothing is cut, why not (the segmenter's last status, as the node's
status line says it).

The recorder's parameters default to demo_recorder's (its ``PARAMETERS``), then to a
demo_recorder params YAML, then to the options given. The scene of a take is the bag's
``/moirl/scene`` the node would have used, else a scene file, else the built-in Kuka scene.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
import re
from typing import Any
import warnings

from moirl_ros import bags, conversions
from moirl_ros.core import recording
from moirl_ros.core.errors import (BagMessageTypeError, BagTopicError,
                                   InvalidDemonstrationError, InvalidJointStateError,
                                   InvalidOptionsError, MoirlError, RecordingInterruptedError)
import numpy as np
import yaml

__all__ = ['RECORDER_OPTIONS', 'TASK', 'BagDemonstration', 'CutTake', 'TakeInfo',
           'read_recorder_params', 'recorder_options', 'take_info']

#: demo_recorder's parameters that change what auto mode makes of a stream.
RECORDER_OPTIONS = ('joint_states_topic', 'robot_name', 'dt', 'velocity_threshold',
                    'still_time', 'speed_window', 'min_samples', 'max_gap', 'max_duration',
                    'effort_source', 'use_receive_time', 'reorder_window', 'estimator')
#: Task whose features a take is described by (irl_node's default ``task``).
TASK = 'kuka'
#: Node names a params file's entry may apply to demo_recorder under.
_NODE_KEYS = ('/**', '**', 'demo_recorder', '/demo_recorder')


# =============================================================================================
# The recorder's parameters
# =============================================================================================


def _node_module():
    """moirl_ros.nodes.demo_recorder (imported late: it brings rclpy)."""
    from moirl_ros.nodes import demo_recorder
    return demo_recorder


def read_recorder_params(path: str | os.PathLike) -> tuple[dict[str, Any], list[str]]:
    """Return demo_recorder's parameters in a ROS params YAML file (``--params-file``).

    Entries keyed ``/**``, ``demo_recorder`` or ``/demo_recorder`` apply, in file order.

    Args:
        path: the YAML file, e.g. config/demo_recorder.yaml.

    Returns:
        (name -> value of each demo_recorder parameter the file sets, notes): a note names
        each parameter the node does not have (the node ignores it too).

    Raises:
        InvalidOptionsError: the file is missing or unreadable, holds no demo_recorder
            entry, or a value has the wrong type.
    """
    defaults = _node_module().PARAMETERS
    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise InvalidOptionsError(f'--params {os.fspath(path)!r}: cannot read it: '
                                  f'{getattr(exc, "strerror", None) or exc}') from None
    except yaml.YAMLError as exc:
        raise InvalidOptionsError(f'--params {os.fspath(path)!r}: not YAML: '
                                  f'{str(exc).splitlines()[0]}') from None
    entries = [entry for key, entry in (data.items() if isinstance(data, dict) else ())
               if key in _NODE_KEYS and isinstance(entry, dict)]
    if not entries:
        keys = ', '.join(map(str, data)) if isinstance(data, dict) else 'none'
        raise InvalidOptionsError(
            f'--params {os.fspath(path)!r}: no demo_recorder parameters (a params file keyed '
            f"'/**' or 'demo_recorder' with 'ros__parameters'; its keys: {keys})")
    found: dict[str, Any] = {}
    notes = []
    for entry in entries:
        params = entry.get('ros__parameters')
        if not isinstance(params, dict):
            raise InvalidOptionsError(f'--params {os.fspath(path)!r}: an entry has no '
                                      "'ros__parameters' mapping")
        for name, value in params.items():
            if name not in defaults:
                notes.append(f'{os.fspath(path)}: {name} is not a demo_recorder parameter '
                             '(ignored, as the node does)')
                continue
            found[name] = _typed(name, value, defaults[name][0], where=os.fspath(path))
    return found, notes


def _typed(name: str, value: Any, default: Any, *, where: str) -> Any:
    """Return a parameter's value as its default's type (an integer for a double is taken)."""
    if isinstance(default, bool):
        ok, kind = isinstance(value, bool), 'true or false'
    elif isinstance(default, int):
        ok, kind = isinstance(value, int) and not isinstance(value, bool), 'an integer'
    elif isinstance(default, float):
        ok, kind = isinstance(value, (int, float)) and not isinstance(value, bool), 'a number'
        value = float(value) if ok else value
    else:
        ok, kind = isinstance(value, str), 'a string'
    if not ok:
        raise InvalidOptionsError(f'{where}: parameter {name} must be {kind}, got {value!r}',
                                  option=name, requirement=kind, value=value)
    return value


def recorder_options(*, params: str | os.PathLike | None = None,
                     **given: Any) -> tuple[dict[str, Any], list[str]]:
    """Return demo_recorder's parameters: its defaults, then a params file's, then ``given``.

    Checked as the node checks them at start.

    Args:
        params: a demo_recorder params YAML file, or None.
        **given: parameter name -> value (None: not given), names of RECORDER_OPTIONS.

    Returns:
        (every parameter of the node -> its value, notes about the params file).

    Raises:
        InvalidOptionsError: an unknown name, a bad params file, or a value the node refuses
            ('parameter NAME must be ...'; option set to NAME).
    """
    node = _node_module()
    unknown = sorted(set(given) - set(RECORDER_OPTIONS))
    if unknown:
        raise InvalidOptionsError(f'take_info takes no recorder option {", ".join(unknown)}; '
                                  f'it takes {", ".join(RECORDER_OPTIONS)}')
    options = {name: default for name, (default, _) in node.PARAMETERS.items()}
    notes: list[str] = []
    if params is not None:
        from_file, notes = read_recorder_params(params)
        options.update(from_file)
        if options['mode'] != 'auto':
            notes.append(f"{os.fspath(params)}: mode is {options['mode']!r}; shown is what "
                         "mode 'auto' would cut")
    for name, value in given.items():
        if value is not None:
            options[name] = _typed(name, value, node.PARAMETERS[name][0], where=name)
    topic = options['joint_states_topic']
    if topic and not topic.startswith(('/', '~')):
        options['joint_states_topic'] = '/' + topic       # as a node in '/' resolves it
    node.DemoRecorder._check_parameters(options)
    return options, notes


# =============================================================================================
# Results
# =============================================================================================


@dataclasses.dataclass(frozen=True)
class CutTake:
    """One motion auto mode cuts, and what the recorder makes of it.

    Attributes:
        index: 1, 2, ... in stream order.
        start: time (s, the stream's clock) of knot 0, or of the motion's start as the
            segmenter saw it when no demonstration was made.
        duration: length (s) of the demonstration (T dt), or of the motion seen.
        knots: T + 1 knots of the demonstration, or None when rejected.
        samples: samples handed to the estimator (the rest around the motion included).
        error: the recorder's reason for rejecting the take, or None.
        features: feature name -> value (the task's features of the demonstration), empty
            when rejected or when they could not be computed.
        feature_error: why the features could not be computed, or None.
        scene: where the scene came from ('bag /moirl/scene ...', a file, 'built-in ...').
        warnings: the recorder's warnings about the demonstration (limits: irl_node
            rejects it) and the learner's own check.
        residual: (n,) standard deviation (rad) of the samples about the smoothing fit, or
            None (interpolating estimator, or rejected).
        demonstrations: ids of the bag's demonstrations that match this take.
    """

    index: int
    start: float
    duration: float
    knots: int | None
    samples: int
    error: str | None = None
    features: dict[str, float] = dataclasses.field(default_factory=dict)
    feature_error: str | None = None
    scene: str = ''
    warnings: tuple[str, ...] = ()
    residual: np.ndarray | None = None
    demonstrations: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class BagDemonstration:
    """A moirl_msgs/Demonstration found in the bag.

    Attributes:
        id: its id.
        topic: the topic it was on.
        start: time (s) of its knot 0 (the trajectory header's stamp), or None when unset.
        knots: trajectory points.
        take: index of the cut take whose knot 0 is within a knot of it, or None.
    """

    id: str  # noqa: A003  (the message's field)
    topic: str
    start: float | None
    knots: int
    take: int | None


@dataclasses.dataclass(frozen=True)
class TakeInfo:
    """What ``moirl take-info`` reports about a bag's JointState stream.

    Attributes:
        path: the bag.
        topic: the JointState topic.
        messages: JointState messages on it.
        robot: the robot whose joints are recorded (the scene's, else robot_name).
        joint_names: (n,) its joints, the order of every (n,) array here.
        options: demo_recorder parameters used (name -> value).
        stream: statistics of the accepted samples, or None when none was accepted.
        rejected: reason -> count of the messages the recorder rejects (reasons of one kind,
            numbers aside, grouped under the first one), in order of appearance.
        repeats: samples dropped as repeats of a stamp already taken.
        takes: the motions auto mode cuts, in stream order.
        events: (time s, text) of what else the recorder says: motions interrupted by a
            gap or discarded after max_duration, clock restarts, robot changes.
        status: the segmenter's status at the end of the stream, or None without samples.
        still_time: the segmenter's still_time (s), for the status text.
        demonstrations: the bag's moirl_msgs/Demonstration messages.
        notes: what else to know (a recovered bag, ignored scenes, params-file notes).
        t0: first accepted stamp (s), the origin of the times printed; None without samples.
        recordings: the bag is demo_recorder's (bag_path): its takes are the recordings it
            holds, each estimated as the recorder did, not cut again by auto mode.
    """

    path: str
    topic: str
    messages: int
    robot: str
    joint_names: tuple[str, ...]
    options: dict[str, Any]
    stream: recording.StreamStatistics | None
    rejected: dict[str, int]
    repeats: int
    takes: tuple[CutTake, ...]
    events: tuple[tuple[float, str], ...]
    status: recording.SegmenterStatus | None
    still_time: float
    demonstrations: tuple[BagDemonstration, ...]
    notes: tuple[str, ...]
    t0: float | None
    recordings: bool = False

    @property
    def nothing_cut_because(self) -> str | None:
        """Why auto mode cuts no motion from the stream, or None when it cuts one."""
        if self.takes:
            return None
        if self.stream is None:
            return (f'no JointState on {self.topic} is accepted (see the rejected messages): '
                    'the recorder has no sample')
        if self.status is None:
            return 'the bag holds no recording'
        return _status_text(self.status, self.still_time, self.options['max_duration'],
                            final=True)

    def _rel(self, t: float | None) -> str:
        if t is None:
            return '-'
        return f'{t - (self.t0 or 0.0):.3f} s'

    def format(self) -> str:  # noqa: A003  (public API)
        """Human-readable report."""
        o = self.options
        stamps = 'arrival time (use_receive_time)' if o['use_receive_time'] else 'header.stamp'
        lines = [f'Bag:       {self.path}',
                 f'Topic:     {self.topic} (sensor_msgs/msg/JointState, {self.messages} '
                 'messages)',
                 f'Robot:     {self.robot} ({", ".join(self.joint_names)})',
                 f"Recorder:  dt {o['dt']:g} s, velocity_threshold {o['velocity_threshold']:g} "
                 f"rad/s, still_time {o['still_time']:g} s, speed_window {o['speed_window']:g} "
                 f"s, min_samples {o['min_samples']}, max_gap {o['max_gap']:g} s,",
                 f"           max_duration {o['max_duration']:g} s, reorder_window "
                 f"{o['reorder_window']:g} s, estimator {o['estimator']}, effort_source "
                 f"{o['effort_source']}, stamps: {stamps}"]
        if self.t0 is not None:
            lines.append(f'Times:     from the first accepted stamp, {self.t0:.6f} s')
        lines.append('Stream:')
        s = self.stream
        if s is None:
            lines.append('  no accepted sample')
        else:
            if s.dropped is None:
                dropped = 'unknown (the stamps jitter by more than 1/8 of a period)'
            else:
                expected = s.samples - s.repeated + s.dropped
                dropped = f'{s.dropped}' + (f' ({100.0 * s.dropped / expected:.1f} %)'
                                            if expected else '')
            j = int(np.argmax(s.position_noise)) if s.position_noise.size else 0
            noise = float(s.position_noise[j]) if s.position_noise.size else 0.0
            cause = ('velocity_threshold' if s.threshold <= o['velocity_threshold']
                     else f'{recording.NOISE_FLOOR_FACTOR:g} x the noise floor')
            lines += [
                f'  samples         {s.samples} over {s.duration:.3f} s',
                f'  rate            {s.rate_hz:.1f} Hz',
                f'  stamp jitter    {s.jitter_s * 1e3:.2f} ms',
                f'  dropped         {dropped}',
                f'  repeated        {s.repeated}',
                f'  out of order    {s.out_of_order}',
                f"  gaps            {s.gaps} (longer than max_gap {o['max_gap']:g} s)",
                f'  position noise  {noise:.2e} rad (largest: {self.joint_names[j]})',
                f'  noise floor     {s.noise_floor:.4f} rad/s (the speed the noise makes in a '
                f"{o['speed_window']:g} s fit)",
                f'  threshold       {s.threshold:.4f} rad/s ({cause})']
        total = sum(self.rejected.values())
        lines.append(f'Rejected:  {total} message(s)' + (':' if total else ''))
        for reason, count in self.rejected.items():
            lines.append(f'  {count:6d}  {reason}')
        if self.repeats:
            lines.append(f'Repeats:   {self.repeats} sample(s) dropped as repeats of a stamp '
                         'already taken')
        lines.append(f'Recordings in the bag: {len(self.takes)} (estimated as the recorder did):'
                     if self.recordings else f'Auto mode cuts {len(self.takes)} motion(s):')
        for take in self.takes:
            lines.extend(self._format_take(take))
        for t, text in self.events:
            lines.append(f'  at {self._rel(t)}: {text}')
        if self.status is not None:
            st = self.status
            speed = '-' if st.speed is None else f'{st.speed:.4f} rad/s'
            lines.append(f'Segmenter at the end: {st.state} for {st.waited:.2f} s (since '
                         f'{self._rel(st.since)}), speed {speed}, threshold {st.threshold:.4f} '
                         f'rad/s, noise floor {st.noise_floor:.4f} rad/s, position noise '
                         f'{st.position_noise:.1e} rad')
        if (why := self.nothing_cut_because) is not None:
            lines.append(f'Nothing cut: {why}')
        if self.demonstrations:
            lines.append(f'Demonstrations in the bag: {len(self.demonstrations)}')
            for d in self.demonstrations:
                where = ('knot-0 time not recorded (its stamp is unset or the publish time)'
                         if d.start is None else f'knot 0 at {self._rel(d.start)}')
                match = (f'take {d.take}' if d.take is not None
                         else 'matches no cut take')
                lines.append(f'  {d.id}  ({d.topic}) {where}, {d.knots} knots: {match}')
        lines.extend(f'Note: {n}' for n in self.notes)
        return '\n'.join(lines)

    def _format_take(self, take: CutTake) -> list[str]:
        head = f'  take {take.index}  at {self._rel(take.start)}, {take.duration:.3f} s, '
        if take.error is not None:
            return [head + f'{take.samples} samples: rejected: {take.error}']
        out = [head + f'{take.knots} knots, {take.samples} samples'
               + (f' (smoothing residual up to {take.residual.max():.1e} rad)'
                  if take.residual is not None else '')
               + (f'; in the bag as {", ".join(take.demonstrations)}'
                  if take.demonstrations else '')]
        if take.feature_error is not None:
            out.append(f'    features: not computed: {take.feature_error}')
        elif take.features:
            out.append(f'    features ({TASK} task, {take.scene}):')
            shown = {n: v for n, v in take.features.items() if v != 0.0}
            width = max([len(n) for n in shown] + [1])
            out.extend(f'      {name:<{width}}  {value:.6g}' for name, value in shown.items())
            if len(shown) < len(take.features):
                out.append(f'      ({len(take.features) - len(shown)} more are 0; --json lists '
                           'every feature)')
        out.extend(f'    warning: {w}' for w in take.warnings)
        return out

    def to_json(self) -> dict[str, Any]:
        """Return the report as JSON-ready data (times in s on the stream's clock)."""
        s = self.stream
        stream = None if s is None else {
            'samples': s.samples, 'duration_s': s.duration, 'rate_hz': s.rate_hz,
            'jitter_s': s.jitter_s, 'dropped': s.dropped, 'repeated': s.repeated,
            'out_of_order': s.out_of_order, 'gaps': s.gaps,
            'position_noise_rad': dict(zip(self.joint_names, s.position_noise.tolist())),
            'position_noise_max_rad': float(s.position_noise.max()) if s.position_noise.size
            else 0.0,
            'noise_floor_rad_s': s.noise_floor, 'threshold_rad_s': s.threshold}
        st = self.status
        status = None if st is None else {
            'state': st.state, 'since_s': st.since, 'last_s': st.last, 'waited_s': st.waited,
            'speed_rad_s': st.speed, 'threshold_rad_s': st.threshold,
            'noise_floor_rad_s': st.noise_floor, 'position_noise_rad': st.position_noise}
        return {
            'bag': self.path, 'topic': self.topic, 'messages': self.messages,
            'robot': self.robot, 'joint_names': list(self.joint_names),
            'options': {k: self.options[k] for k in RECORDER_OPTIONS}, 't0_s': self.t0,
            'recordings': self.recordings,
            'stream': stream,
            'rejected': {'count': sum(self.rejected.values()),
                         'reasons': [{'reason': r, 'count': c}
                                     for r, c in self.rejected.items()]},
            'repeats_dropped': self.repeats,
            'takes': [{
                'index': t.index, 'start_s': t.start, 'duration_s': t.duration,
                'knots': t.knots, 'samples': t.samples, 'rejected': t.error,
                'features': dict(t.features), 'feature_error': t.feature_error,
                'scene': t.scene, 'warnings': list(t.warnings),
                'residual_rad': None if t.residual is None else t.residual.tolist(),
                'demonstrations': list(t.demonstrations)} for t in self.takes],
            'events': [{'time_s': t, 'text': text} for t, text in self.events],
            'segmenter': status, 'nothing_cut_because': self.nothing_cut_because,
            'demonstrations': [dataclasses.asdict(d) for d in self.demonstrations],
            'notes': list(self.notes)}


def _speed_text(status: recording.SegmenterStatus) -> str:
    """Return the node's words for the segmenter's speed, threshold and noise."""
    return _node_module().DemoRecorder._speed_text(status)


def _status_text(status: recording.SegmenterStatus, still_time: float, max_duration: float,
                 *, final: bool = False) -> str:
    """Why the segmenter cuts nothing, as demo_recorder's status line says it."""
    end = ' by the end of the stream' if final else ''
    if status.state == recording.MotionSegmenter.SETTLING:
        text = (f'for {status.waited:.1f} s the arm has not been still for still_time '
                f'({still_time:g} s), which a motion must start from')
    elif status.state == recording.MotionSegmenter.MOVING:
        text = (f'motion in progress for {status.waited:.1f} s: it has not come to rest (below '
                f'the threshold for {still_time:g} s){end}; discarded after max_duration '
                f'({max_duration:g} s)')
    else:
        text = (f'the arm has been still (armed) for {status.waited:.1f} s and has not moved '
                f'faster than the threshold{end}')
    return text + _speed_text(status)


# =============================================================================================
# The recorder on a bag
# =============================================================================================


class _Scene:
    """A scene a take is described in: its message (or None), task, robot and label."""

    def __init__(self, task, label: str, msg: Any = None) -> None:
        self.task = task
        self.robot = task.robot
        self.label = label
        self.msg = msg


class _AutoMode:
    """demo_recorder's auto mode on messages in arrival order: the node's steps, without ROS.

    Args:
        options: the node's parameters (recorder_options).
        robot: the robot of robot_name (before any scene).
        fallback: the scene of takes for which the bag holds none.
    """

    def __init__(self, options: dict[str, Any], robot, fallback: _Scene) -> None:
        node = _node_module()
        self.o = options
        self.clock_restart = node.CLOCK_RESTART_SAMPLES
        self.robot = robot
        self.joint_names = tuple(robot.joint_names)
        self.fallback = fallback
        self.scene: _Scene | None = None
        self.order = recording.StampOrder(float(options['reorder_window']))
        self.segmenter = recording.MotionSegmenter(
            velocity_threshold=float(options['velocity_threshold']),
            still_time=float(options['still_time']), max_gap=float(options['max_gap']),
            speed_window=float(options['speed_window']))
        self.pending: list[tuple[tuple[str, ...], recording.Samples]] = []
        self.takes: list[CutTake] = []
        self.events: list[tuple[float, str]] = []
        self.rejected: dict[str, int] = {}
        self._kinds: dict[str, str] = {}
        self.notes: list[str] = []
        self.repeats = 0
        self.stamps: list[float] = []
        self.q: list[np.ndarray] = []
        self._backwards = 0
        self._last = 0.0
        #: A demo_recorder bag: each Demonstration closes the samples of its recording.
        self.recordings = False
        self.buffer = recording.SampleBuffer()
        self.groups: list[int] = []           # index into stamps where each recording ends

    # ---------------------------------------------------------------- joint states
    def joint_state(self, msg: Any, receive_ns: int) -> None:
        """One JointState as the node's subscription callback takes it."""
        if self.o['use_receive_time']:
            stamp = receive_ns * 1e-9
        else:
            stamp = conversions.time_to_seconds(msg.header.stamp)
        try:
            q, v, tau = conversions.joint_state_sample(msg, joint_names=self.joint_names,
                                                       stamp=stamp)
            self.stamps.append(stamp)
            self.q.append(q)
            released = self.order.push(stamp, (q, v, tau), content=q.tobytes())
        except InvalidJointStateError as exc:
            if 'back in time' in str(exc):
                self._backwards += 1
            self._reject(str(exc))
            if self._backwards >= self.clock_restart:
                self.events.append((self._last, f'{self._backwards} samples in a row went back '
                                    "in time: the source's clock restarted; discarding any "
                                    'recording in progress'))
                self._backwards = 0
                self.order.clear()
                self.segmenter.abort()
            return
        self._backwards = 0
        if released is None:
            self.repeats += 1
        for stamp, sample in released or ():
            self._take(stamp, *sample)

    def _reject(self, reason: str) -> None:
        kind = re.sub(r'\d+(\.\d+)?', '#', reason)      # as the node's RejectionLog groups
        first = self._kinds.setdefault(kind, reason)
        self.rejected[first] = self.rejected.get(first, 0) + 1

    def _take(self, stamp: float, q, v, tau) -> None:
        self._last = stamp
        if self.recordings:
            self.buffer.append(stamp, q, v, tau)
            return
        try:
            samples = self.segmenter.update(stamp, q, v, tau)
        except RecordingInterruptedError as exc:
            self.events.append((stamp, f'motion not recorded: {exc}'))
            return
        if self.segmenter.duration > self.o['max_duration']:
            self.events.append((stamp, 'recording discarded: the arm has moved for more than '
                                f"max_duration ({self.o['max_duration']} s) without coming to "
                                'rest' + _speed_text(self.segmenter.status())))
            self.segmenter.abort()
        if samples is not None:
            if self.scene is None:
                self.pending.append((self.joint_names, samples))
            else:
                self._finish(samples, self.scene)

    def demonstration(self) -> None:
        """Close a recording of a demo_recorder bag at its Demonstration: estimate its samples.

        They are estimated as the node estimated them: handed over whole by the segmenter
        (rest before and after the motion), cut where the smoothed speed crosses the
        threshold.
        """
        for stamp, sample in self.order.flush():
            self._take(stamp, *sample)
        self.order.clear()
        self.groups.append(len(self.stamps))
        if not len(self.buffer):
            return
        samples = self.buffer.samples()
        samples = dataclasses.replace(samples, span=(float(samples.times[0]),
                                                     float(samples.times[-1])))
        self.buffer.clear()
        self._finish(samples, self.scene or self.fallback)

    def end(self) -> None:
        """End the bag: release the samples held for reordering, finish scene-less takes."""
        for stamp, sample in self.order.flush():
            self._take(stamp, *sample)
        pending, self.pending = self.pending, []
        for names, samples in pending:
            self._finish_pending(names, samples, self.fallback)
        self.takes.sort(key=lambda t: t.index)

    # ---------------------------------------------------------------- scenes
    def scene_msg(self, msg: Any) -> None:
        """One moirl_msgs/Scene, checked as the node checks it."""
        msg = dataclasses.replace(msg, robot_name=msg.robot_name or self.o['robot_name'])
        try:
            task = conversions.task_from_scene_msg(msg, task=TASK)
        except MoirlError as exc:
            self.notes.append(f'Scene {msg.name!r} on {bags.SCENE_TOPIC} ignored (as the '
                              f'recorder ignores it): {exc}')
            return
        scene = _Scene(task, f'scene {msg.name!r} from the bag', msg)
        names = tuple(scene.robot.joint_names)
        if names != self.joint_names:
            if self.segmenter.recording:
                self.events.append((self._last, f'Scene {msg.name!r} changes the robot to '
                                    f'{msg.robot_name!r}: the recording in progress is '
                                    'discarded'))
            self.segmenter.abort()
            self.order.clear()
            # The statistics describe one robot's joints: from here on.
            self.stamps.clear()
            self.q.clear()
            self.notes.append(f'Scene {msg.name!r} changes the robot to {msg.robot_name!r}: '
                              'the stream statistics are of the samples after it')
        self.robot, self.joint_names, self.scene = scene.robot, names, scene
        pending, self.pending = self.pending, []
        for names_then, samples in pending:
            self._finish_pending(names_then, samples, scene)

    def _finish_pending(self, names: tuple[str, ...], samples: recording.Samples,
                        scene: _Scene) -> None:
        if names != tuple(scene.robot.joint_names):
            self._add_take(samples, error=(
                f"recorded for joints {list(names)}, but the scene's robot has "
                f'{list(scene.robot.joint_names)}'))
            return
        self._finish(samples, scene)

    # ---------------------------------------------------------------- takes
    def _add_take(self, samples: recording.Samples, **fields) -> None:
        index = len(self.takes) + 1
        start, stop = samples.span or (float(samples.times[0]), float(samples.times[-1]))
        fields.setdefault('start', start)
        fields.setdefault('duration', stop - start)
        self.takes.append(CutTake(index=index, knots=fields.pop('knots', None),
                                  samples=len(samples), **fields))

    def _finish(self, samples: recording.Samples, scene: _Scene) -> None:
        """Validate and estimate as the node's _finish does; then the task's features."""
        o = self.o
        try:
            smoothing = o['estimator'] == 'smoothing'
            times = recording.validate_samples(
                samples.times, samples.q, samples.v, samples.tau, min_samples=o['min_samples'],
                max_gap=o['max_gap'], sort=smoothing)[0]
            recording.knot_times(times[0], times[-1], o['dt'])
            cut = samples.span is not None and smoothing
            estimate = recording.estimate_trajectory(
                samples.times, samples.q, samples.v, samples.tau, dt=o['dt'],
                model=scene.robot.model, effort_source=o['effort_source'],
                min_samples=o['min_samples'], max_gap=o['max_gap'], estimator=o['estimator'],
                span=samples.span,
                motion_threshold=self.segmenter.velocity_threshold if cut else None)
        except (InvalidDemonstrationError, InvalidOptionsError) as exc:
            self._add_take(samples, error=str(exc), scene=scene.label)
            return
        from moirl_ros.core.tasks.kuka import demonstration_limit_problem

        traj = estimate.trajectory
        notes = []
        problem = demonstration_limit_problem(scene.robot, traj)
        if problem:
            notes.append(f'{problem}; irl_node rejects it')
        features: dict[str, float] = {}
        feature_error = None
        try:
            checked = scene.task.check_demonstration(traj, any_horizon=True)
        except MoirlError as exc:
            if not problem or problem not in str(exc):
                notes.append(f'irl_node rejects it: {exc}')
            checked = traj
        try:
            ocp = scene.task.make_ocp(x0=checked.xs[0], horizon=checked.horizon)
            values = ocp.features(checked)
            features = {name: float(value) for name, value in zip(ocp.feature_names, values)}
        except (MoirlError, ValueError) as exc:
            feature_error = str(exc)
        self._add_take(samples, start=estimate.start, duration=traj.horizon * traj.dt,
                       knots=traj.horizon + 1, features=features, feature_error=feature_error,
                       scene=scene.label, warnings=tuple(notes),
                       residual=None if estimate.fit is None else estimate.fit.residual)


def _check_joint_topic(reader: bags.BagReader, topic: str) -> None:
    info = reader.topics.get(topic)
    if info is None:
        states = sorted(t.name for t in reader.topics.values()
                        if t.msgtype == bags.JOINT_STATE_TYPE)
        hint = (f'; its JointState topics: {", ".join(states)}' if states
                else '; it has no sensor_msgs/msg/JointState topic')
        raise BagTopicError(f'{reader.path}: no topic {topic} in the bag (it has '
                            f'{", ".join(sorted(reader.topics)) or "none"}){hint}')
    if info.msgtype != bags.JOINT_STATE_TYPE:
        raise BagMessageTypeError(f'{reader.path}: topic {topic} carries {info.msgtype}, not '
                                  f'{bags.JOINT_STATE_TYPE}')
    if info.count == 0:
        raise BagTopicError(f'{reader.path}: topic {topic} holds no messages')


def _recorder_layout(reader: bags.BagReader, scene_topics: list[str],
                     demo_topics: list[str]) -> bool:
    """Whether a bag is demo_recorder's: each Demonstration with its Scene at its bag time.

    (:class:`moirl_ros.bags.DemonstrationBag` writes a recording's samples, then the Scene and
    the Demonstration; a recording of the live topics has the latched scene once.)
    """
    if not scene_topics or not demo_topics:
        return False
    scenes = [m.timestamp_ns for m in reader.messages(topics=scene_topics)]
    demos = [m.timestamp_ns for m in reader.messages(topics=demo_topics)]
    return bool(demos) and len(scenes) == len(demos) and set(demos) <= set(scenes)


def _demonstration(message: bags.BagMessage) -> tuple[str, float | None, int, float | None]:
    """(id, knot-0 time or None, knots, dt or None) of a Demonstration message."""
    msg = message.message
    points = msg.trajectory.points
    start = conversions.time_to_seconds(msg.trajectory.header.stamp)
    if start == conversions.time_to_seconds(msg.header.stamp):
        start = 0.0     # stamped with its publish time (a recorder before knot-0 stamps)
    dt = (conversions.time_to_seconds(points[1].time_from_start)
          - conversions.time_to_seconds(points[0].time_from_start)) if len(points) > 1 else None
    return str(msg.id), start if start > 0 else None, len(points), dt


def take_info(path: str | os.PathLike, *, topic: str | None = None, robot: str | None = None,
              scene: str | os.PathLike | None = None, params: str | os.PathLike | None = None,
              dt: float | None = None, velocity_threshold: float | None = None,
              still_time: float | None = None, speed_window: float | None = None,
              min_samples: int | None = None, max_gap: float | None = None,
              max_duration: float | None = None, effort_source: str | None = None,
              use_receive_time: bool | None = None, reorder_window: float | None = None,
              estimator: str | None = None) -> TakeInfo:
    """Run demo_recorder's auto mode on a bag's JointState stream and say what it makes.

    Every option left None is demo_recorder's parameter of that name (``topic``:
    joint_states_topic, ``robot``: robot_name) from ``params``, else the node's default.

    Args:
        path: rosbag2 bag (directory, or a .mcap / .db3 file): of ``moirl record``, of
            demo_recorder's ``bag_path`` or of ``ros2 bag record``.
        topic: the sensor_msgs/JointState topic.
        robot: robot whose joints are recorded while the bag has no scene naming one.
        scene: scene YAML file of takes recorded before any /moirl/scene of the bag (and of
            all of them in a bag without one); None: the built-in Kuka scene.
        params: a demo_recorder params YAML file (config/demo_recorder.yaml).
        dt, velocity_threshold, still_time, speed_window, min_samples, max_gap, max_duration,
            effort_source, use_receive_time, reorder_window, estimator: demo_recorder's
            parameters.

    Returns:
        TakeInfo.

    Raises:
        BagError: no such bag, or it cannot be read.
        BagTopicError: no such topic in the bag, or it holds no messages.
        BagMessageTypeError: the topic is not sensor_msgs/msg/JointState.
        UnknownRobotError: no robot of that name.
        InvalidSceneError: the scene file cannot be used.
        InvalidOptionsError: a parameter the node would refuse.
    """
    from moirl_ros.core.tasks import get_task
    from moirl_ros.robots import load_robot

    options, notes = recorder_options(
        params=params, joint_states_topic=topic, robot_name=robot, dt=dt,
        velocity_threshold=velocity_threshold, still_time=still_time,
        speed_window=speed_window, min_samples=min_samples, max_gap=max_gap,
        max_duration=max_duration, effort_source=effort_source,
        use_receive_time=use_receive_time, reorder_window=reorder_window, estimator=estimator)
    robot_model = load_robot(options['robot_name'])
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', bags.BagRecoveredWarning)      # in reader.notes
        reader = bags.open_bag(path)
    with reader:
        topic_name = options['joint_states_topic']
        _check_joint_topic(reader, topic_name)
        fallback = (_Scene(get_task(TASK, scene=scene), f'scene file {os.fspath(scene)}')
                    if scene is not None else
                    _Scene(get_task(TASK), f'built-in {TASK} scene (the bag has none before '
                           'the take)'))
        auto = _AutoMode(options, robot_model, fallback)
        scene_topics = [name for name, t in reader.topics.items()
                        if name == bags.SCENE_TOPIC and t.msgtype == bags.SCENE_TYPE]
        demo_topics = [name for name, t in reader.topics.items()
                       if t.msgtype == bags.DEMONSTRATION_TYPE]
        for name in scene_topics + demo_topics:
            if not reader.can_deserialize(reader.topics[name].msgtype):
                notes.append(f'{name} ({reader.topics[name].msgtype}) cannot be decoded here: '
                             'not read')
        readable = [n for n in scene_topics + demo_topics
                    if reader.can_deserialize(reader.topics[n].msgtype)]
        auto.recordings = _recorder_layout(reader, scene_topics, demo_topics)
        if auto.recordings:
            notes.append(
                "a demo_recorder bag (bag_path): it holds each demonstration's own samples, "
                f'with {recording.CONTEXT_S:g} s of rest before the motion, too little for auto '
                'mode to cut them again; each is estimated as the recorder did, in its scene')
        found = []
        for message in reader.messages(topics=[topic_name] + readable):
            if message.topic == topic_name:
                auto.joint_state(message.message, message.timestamp_ns)
            elif message.topic in scene_topics:
                auto.scene_msg(message.message)
            else:
                found.append((message.topic, *_demonstration(message)))
                if auto.recordings:
                    auto.demonstration()
        auto.end()
        messages = reader.topics[topic_name].count
        notes = list(reader.notes) + auto.notes + notes
    return _report(path, topic_name, messages, auto, options, found, notes)


def _report(path, topic: str, messages: int, auto: _AutoMode, options: dict[str, Any],
            found: list, notes: list[str]) -> TakeInfo:
    """Put the recorder's results together, the bag's demonstrations matched to takes."""
    stamps = np.array(auto.stamps, dtype=float)
    q = np.array(auto.q, dtype=float).reshape(len(auto.stamps), len(auto.joint_names))

    def statistics(k0: int, k1: int) -> recording.StreamStatistics:
        return recording.stream_statistics(stamps[k0:k1], q[k0:k1],
                                           velocity_threshold=options['velocity_threshold'],
                                           speed_window=options['speed_window'],
                                           max_gap=options['max_gap'])

    stream = statistics(0, stamps.size) if stamps.size else None
    if stream is not None and auto.recordings:
        # Recordings apart in time: losses and lengths within each; rate, jitter and noise
        # (robust to the steps between them) of all.
        ends = sorted({k for k in auto.groups if 0 < k < stamps.size} | {stamps.size})
        parts = [statistics(k0, k1) for k0, k1 in zip([0] + ends[:-1], ends) if k1 > k0]
        stream = dataclasses.replace(
            stream, duration=sum(p.duration for p in parts),
            dropped=(None if any(p.dropped is None for p in parts)
                     else sum(p.dropped for p in parts)),
            gaps=sum(p.gaps for p in parts),
            repeated=sum(p.repeated for p in parts),
            out_of_order=sum(p.out_of_order for p in parts))
    demos = []
    matched: dict[int, list[str]] = {}
    for demo_topic, demo_id, start, knots, demo_dt in found:
        within = (demo_dt or options['dt']) * (1.0 + 1e-6)
        take = None
        if auto.recordings and len(demos) < len(auto.takes):
            take = auto.takes[len(demos)].index       # made of the samples before it
            matched.setdefault(take, []).append(demo_id)
        elif start is not None:
            near = [t for t in auto.takes
                    if t.knots is not None and abs(t.start - start) <= within]
            if near:
                take = min(near, key=lambda t: abs(t.start - start)).index
                matched.setdefault(take, []).append(demo_id)
        demos.append(BagDemonstration(id=demo_id, topic=demo_topic, start=start, knots=knots,
                                      take=take))
    takes = tuple(dataclasses.replace(t, demonstrations=tuple(matched.get(t.index, ())))
                  for t in auto.takes)
    status = auto.segmenter.status() if stamps.size and not auto.recordings else None
    return TakeInfo(
        path=os.fspath(path), topic=topic, messages=messages, robot=auto.robot.name,
        joint_names=tuple(auto.joint_names), options=dict(options), stream=stream,
        rejected=dict(auto.rejected), repeats=auto.repeats, takes=takes,
        events=tuple(auto.events), status=status, still_time=float(options['still_time']),
        demonstrations=tuple(demos), notes=tuple(notes),
        t0=float(stamps.min()) if stamps.size else None, recordings=auto.recordings)
