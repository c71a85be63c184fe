"""Conversions between moirl_msgs / ROS messages and the package's core objects.

Each section converts one message family; functions raise the package's errors
(:mod:`moirl_ros.core.errors`) naming the offending field, never a bare ValueError.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

from moirl_ros.core.errors import InvalidSceneError
from moirl_ros.robots import Box, Scene as GeometryScene
import numpy as np

# =============================================================================================
# Scene  <->  moirl_msgs/Scene
# =============================================================================================


@dataclass(frozen=True)
class SceneSpec:
    """Everything a moirl_msgs/Scene carries, as core objects.

    Attributes:
        name: scene name (informative), e.g. ``'kuka'``.
        robot_name: name for :func:`moirl_ros.robots.load_robot`, e.g. ``'iiwa14'``.
        boxes: obstacle boxes (their names travel in the message's ``obstacle_names``).
        goal: (3,) end-effector goal (m), or None for a scene without a goal.
        joint_names: (nq,) joint names of ``start``.
        start: (nq,) start configuration (rad).
        frame_id: frame of every position (the robot base frame).
    """

    name: str = ''
    robot_name: str = 'iiwa14'
    boxes: tuple[Box, ...] = ()
    goal: np.ndarray | None = None
    joint_names: tuple[str, ...] = ()
    start: np.ndarray = field(default_factory=lambda: np.zeros(0))
    frame_id: str = 'world'

    def __post_init__(self) -> None:
        start = np.asarray(self.start, dtype=float).reshape(-1)
        names = tuple(str(n) for n in self.joint_names)
        if start.shape != (len(names),):
            raise InvalidSceneError(f'scene {self.name!r}: start has {start.size} values for '
                                    f'{len(names)} joint names')
        if not np.isfinite(start).all():
            raise InvalidSceneError(f'scene {self.name!r}: start must be finite, got '
                                    f'{start.tolist()}')
        goal = None
        if self.goal is not None:
            goal = np.asarray(self.goal, dtype=float).reshape(-1)
            if goal.shape != (3,) or not np.isfinite(goal).all():
                raise InvalidSceneError(f'scene {self.name!r}: goal must be 3 finite numbers, '
                                        f'got {self.goal!r}')
        object.__setattr__(self, 'start', start)
        object.__setattr__(self, 'joint_names', names)
        object.__setattr__(self, 'goal', goal)
        object.__setattr__(self, 'boxes', tuple(self.boxes))

    @property
    def geometry(self) -> GeometryScene:
        """The boxes and goal as :class:`moirl_ros.robots.Scene` (for ``RobotModel.mjcf``)."""
        return GeometryScene(boxes=self.boxes, goal=self.goal)


def _quaternion_wxyz(rotation: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (w, x, y, z) of a (3, 3) rotation matrix (Shepperd's method)."""
    r = np.asarray(rotation, dtype=float)
    trace = np.trace(r)
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(0.0, 1.0 + r[i, i] - r[j, j] - r[k, k]))
        q = [0.0] * 4
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    out = np.array(q)
    return out / np.linalg.norm(out)


def _rotation(w: float, x: float, y: float, z: float, *, what: str) -> np.ndarray:
    """(3, 3) rotation matrix of a quaternion, normalised; raises if it is not finite or 0."""
    q = np.array([w, x, y, z], dtype=float)
    norm = float(np.linalg.norm(q))
    if not np.isfinite(q).all() or norm < 1e-9:
        raise InvalidSceneError(f'{what}: orientation must be a finite non-zero quaternion, '
                                f'got (w, x, y, z) = {q.tolist()}')
    w, x, y, z = q / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def scene_to_msg(scene, *, stamp=None):
    """Return a moirl_msgs/Scene of a scene.

    Args:
        scene: a :class:`SceneSpec`, or any object with the same attributes (``boxes``,
            ``goal``; optional ``name``, ``robot_name`` or ``robot``, ``joint_names``,
            ``start``, ``frame_id``), e.g. a :class:`moirl_ros.core.tasks.kuka.KukaScene`;
            without ``joint_names`` but with a ``start`` the robot's joint names are used.
        stamp: builtin_interfaces/Time of the header, or None for zero.

    Returns:
        moirl_msgs.msg.Scene; obstacles are SolidPrimitive BOX with full edge lengths
        (2 x half extents), a scene without goal has a NaN goal.
    """
    from geometry_msgs.msg import Point, Pose
    from shape_msgs.msg import SolidPrimitive

    from moirl_msgs.msg import Scene as SceneMsg

    msg = SceneMsg()
    msg.header.frame_id = str(getattr(scene, 'frame_id', 'world'))
    if stamp is not None:
        msg.header.stamp = stamp
    msg.robot_name = str(getattr(scene, 'robot_name', None) or getattr(scene, 'robot', ''))
    msg.name = str(getattr(scene, 'name', ''))
    goal = getattr(scene, 'goal', None)
    g = (math.nan,) * 3 if goal is None else tuple(float(v) for v in np.ravel(goal))
    msg.goal = Point(x=g[0], y=g[1], z=g[2])
    for box in getattr(scene, 'boxes', ()):
        msg.obstacles.append(SolidPrimitive(
            type=SolidPrimitive.BOX, dimensions=[float(2.0 * h) for h in box.half_extents]))
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = (float(v) for v in box.position)
        w, x, y, z = _quaternion_wxyz(box.rotation)
        pose.orientation.w, pose.orientation.x = float(w), float(x)
        pose.orientation.y, pose.orientation.z = float(y), float(z)
        msg.obstacle_poses.append(pose)
        msg.obstacle_names.append(str(box.name))
    msg.start_positions = [float(v) for v in np.ravel(getattr(scene, 'start', ()))]
    names = getattr(scene, 'joint_names', None)
    if names is None and msg.start_positions:
        from moirl_ros.robots import load_robot
        names = load_robot(msg.robot_name).joint_names  # a task scene names only its robot
    msg.joint_names = [str(n) for n in names or ()]
    return msg


def scene_from_msg(msg) -> SceneSpec:
    """Return the :class:`SceneSpec` of a moirl_msgs/Scene, validated.

    Args:
        msg: moirl_msgs.msg.Scene.

    Returns:
        The scene; boxes keep the message's obstacle names (``box_0``, ``box_1``, ... in
        message order when it has none); a NaN goal becomes None.

    Raises:
        InvalidSceneError: obstacles and poses of different lengths, a primitive that is not a
            box with 3 positive dimensions, a non-finite pose or goal, a zero quaternion, or
            joint names and start positions of different lengths.
    """
    from shape_msgs.msg import SolidPrimitive

    if len(msg.obstacles) != len(msg.obstacle_poses):
        raise InvalidSceneError(f'scene {msg.name!r}: {len(msg.obstacles)} obstacles but '
                                f'{len(msg.obstacle_poses)} obstacle poses')
    names = list(getattr(msg, 'obstacle_names', None) or [])
    if names and len(names) != len(msg.obstacles):
        raise InvalidSceneError(f'scene {msg.name!r}: {len(msg.obstacles)} obstacles but '
                                f'{len(names)} obstacle names')
    names = names or [f'box_{i}' for i in range(len(msg.obstacles))]
    boxes = []
    for i, (prim, pose) in enumerate(zip(msg.obstacles, msg.obstacle_poses)):
        what = f'scene {msg.name!r} obstacle {i}'
        dims = np.asarray(prim.dimensions, dtype=float)
        if prim.type != SolidPrimitive.BOX or dims.shape != (3,):
            raise InvalidSceneError(f'{what}: only BOX primitives with 3 dimensions are '
                                    f'supported, got type {prim.type} with {dims.size} '
                                    'dimensions')
        if not (np.isfinite(dims).all() and (dims > 0).all()):
            # Named in the message's own terms (Box would report the halved extents).
            raise InvalidSceneError(f'{what} ({names[i]!r}): dimensions must be 3 positive '
                                    f'numbers, got {dims.tolist()}')
        p, o = pose.position, pose.orientation
        rot = _rotation(o.w, o.x, o.y, o.z, what=what)
        # Box validates the pose's finiteness and names the box in its message.
        boxes.append(Box(str(names[i]), np.array([p.x, p.y, p.z]), 0.5 * dims, rot))
    g = np.array([msg.goal.x, msg.goal.y, msg.goal.z], dtype=float)
    if np.isnan(g).all():
        goal = None
    elif not np.isfinite(g).all():
        raise InvalidSceneError(f'scene {msg.name!r}: goal must be finite, got {g.tolist()}')
    else:
        goal = g
    return SceneSpec(name=msg.name, robot_name=msg.robot_name, boxes=tuple(boxes), goal=goal,
                     joint_names=tuple(msg.joint_names),
                     start=np.asarray(msg.start_positions, dtype=float),
                     frame_id=msg.header.frame_id or 'world')


def scenes_equal(a, b, *, atol: float = 1e-12) -> bool:
    """Whether two scenes (SceneSpec-like) have the same geometry, joints and start.

    Box names are compared too.

    Args:
        a: a scene.
        b: a scene.
        atol: tolerance on every number.
    """
    def close(x, y) -> bool:
        if x is None or y is None:
            return x is None and y is None
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        return x.shape == y.shape and bool(np.allclose(x, y, atol=atol, rtol=0.0))

    if len(a.boxes) != len(b.boxes) or tuple(a.joint_names) != tuple(b.joint_names):
        return False
    for ba, bb in zip(a.boxes, b.boxes):
        if not (ba.name == bb.name and close(ba.position, bb.position)
                and close(ba.half_extents, bb.half_extents)
                and close(ba.rotation, bb.rotation)):
            return False
    return close(a.goal, b.goal) and close(a.start, b.start)


# =============================================================================================
# (the lead's sections - Demonstration, CostWeights, JointState ... - go below this line)
# =============================================================================================


# =============================================================================================
# Demonstration, CostWeights, JointState  <->  core objects            (demo_recorder section)
#
# Duck-typed on field names, so they also take rosbags' deserialised messages (same field
# names; arrays may be numpy arrays, nested Time/Duration objects have sec and nanosec).
# =============================================================================================

from typing import NamedTuple  # noqa: E402, I100  (this section's own imports)

from moirl_ros.core.demo import DT_RTOL, MIN_KNOTS, Trajectory  # noqa: E402
from moirl_ros.core.errors import (InvalidDemonstrationError,  # noqa: E402
                                   InvalidJointStateError, InvalidWeightsError)

#: Largest deviation of a knot's time_from_start from k * dt: Durations carry whole ns.
_KNOT_TIME_ATOL_NS = 1.0


def time_to_seconds(stamp) -> float:
    """Seconds of a builtin_interfaces Time or Duration (anything with sec and nanosec)."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def _time_parts(seconds: float) -> tuple[int, int]:
    """(sec, nanosec) of a non-negative time in s, rounded to the nanosecond."""
    total = int(round(seconds * 1e9))
    return total // 1_000_000_000, total % 1_000_000_000


def _float_array(values, *, what: str, error=InvalidDemonstrationError) -> np.ndarray:
    try:
        return np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise error(f'{what} is not a numeric array: {exc}') from exc


class JointStateArrays(NamedTuple):
    """Arrays of one sensor_msgs/JointState, joints in the requested order.

    Attributes:
        position: (n,) rad.
        velocity: (n,) rad/s, or None when the message carries none.
        effort: (n,) Nm, or None when the message carries none.
    """

    position: np.ndarray
    velocity: np.ndarray | None
    effort: np.ndarray | None


def joint_state_arrays(msg, *, joint_names=None, require_velocity: bool = True,
                       require_effort: bool = False) -> JointStateArrays:
    """Return validated arrays of a sensor_msgs/JointState, reordered by joint name.

    JointState allows empty velocity and effort arrays (not measured); any other length must
    equal the number of names.

    Args:
        msg: sensor_msgs/JointState (or a rosbags object with name, position, velocity,
            effort).
        joint_names: (n,) the joints wanted, in the order wanted; the message must carry
            these (any order), and any others it carries are ignored. None keeps the
            message's order.
        require_velocity: raise when the message has no velocities (a controller needs
            them; a recorder can differentiate).
        require_effort: raise when the message has no efforts.

    Returns:
        JointStateArrays (position, velocity, effort); unpacks as a 3-tuple.

    Raises:
        InvalidJointStateError: mismatched lengths, NaN or infinite values of a wanted
            joint, duplicate or missing joint names, missing velocities or efforts when
            required.
    """
    names = [str(n) for n in msg.name]
    n = len(names)
    if n == 0:
        raise InvalidJointStateError('JointState has no joint names')
    if len(set(names)) != n:
        dup = sorted({x for x in names if names.count(x) > 1})
        raise InvalidJointStateError(f'JointState repeats joint names {dup}')
    arrays = {}
    for field_name in ('position', 'velocity', 'effort'):
        arr = _float_array(getattr(msg, field_name), what=f'JointState {field_name}',
                           error=InvalidJointStateError)
        if arr.size == 0 and field_name != 'position':
            arrays[field_name] = None
            continue
        if arr.size != n:
            raise InvalidJointStateError(
                f'JointState has {n} names but {arr.size} {field_name} values')
        arrays[field_name] = arr
    if require_velocity and arrays['velocity'] is None:
        raise InvalidJointStateError('JointState carries no velocities')
    if require_effort and arrays['effort'] is None:
        raise InvalidJointStateError('JointState carries no efforts')
    if joint_names is not None:
        # A robot's /joint_states often names more joints (a gripper, a second arm): those
        # are not ours and are ignored; every joint of ours must be there.
        wanted = [str(j) for j in joint_names]
        missing = [x for x in wanted if x not in names]
        if missing:
            others = [x for x in names if x not in wanted]
            raise InvalidJointStateError(
                f'JointState lacks joints of the robot: missing {missing}'
                + (f' (it names {others} instead)' if others else ''))
        order = [names.index(j) for j in wanted]
        names = wanted
        arrays = {k: None if a is None else a[order] for k, a in arrays.items()}
    for field_name, arr in arrays.items():
        if arr is not None and not np.isfinite(arr).all():
            bad = [names[i] for i in np.flatnonzero(~np.isfinite(arr))]
            raise InvalidJointStateError(f'JointState {field_name} is NaN or infinite for {bad}')
    return JointStateArrays(arrays['position'], arrays['velocity'], arrays['effort'])


def joint_state_sample(msg, *, joint_names, stamp: float) -> JointStateArrays:
    """Return the arrays of a JointState a recorder takes: positions, any velocities, efforts.

    The one check of a recorded sample (demo_recorder and ``moirl take-info``): the robot's
    joints with positions, and a stamp that is set.

    Args:
        msg: sensor_msgs/JointState (or a rosbags object with the same fields).
        joint_names: (n,) the robot's joints, in its order.
        stamp: the sample's time (s): its header stamp, or its arrival time.

    Raises:
        InvalidJointStateError: as :func:`joint_state_arrays`, or a zero stamp.
    """
    # The content first: an empty message is one without joints, not an unstamped one.
    arrays = joint_state_arrays(msg, joint_names=joint_names, require_velocity=False)
    if stamp <= 0.0:
        raise InvalidJointStateError('JointState header.stamp is zero (set use_receive_time '
                                     'for unstamped sources)')
    return arrays


def demonstration_to_msg(traj: Trajectory, *, scene_msg, joint_names, demo_id: str,
                         stamp=None, start: float | None = None):
    """Return a moirl_msgs/Demonstration of a trajectory.

    Args:
        traj: Trajectory with xs (T+1, 2n) = [q, v] and us (T, n).
        scene_msg: moirl_msgs/Scene the demonstration was shown in.
        joint_names: (n,) joint names, the order of q, v and u.
        demo_id: the demonstration's id (e.g. ``'demo-0003'``).
        stamp: builtin_interfaces/Time of the header, or None for zero.
        start: time (s) of knot 0 on the recorded stream's clock, the trajectory header's
            stamp (JointTrajectory's meaning: when the trajectory starts); None: ``stamp``.

    Returns:
        moirl_msgs.msg.Demonstration; knot k has positions q_k, velocities v_k, efforts u_k
        (the last knot repeats u_{T-1}) and time_from_start k * dt.

    Raises:
        InvalidDemonstrationError: the trajectory's shapes do not fit n joints, or it fails
            validate_trajectory (NaN, fewer than MIN_KNOTS knots, bad dt).
    """
    from builtin_interfaces.msg import Duration, Time
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from moirl_msgs.msg import Demonstration
    from moirl_ros.core.demo import validate_trajectory

    names = [str(j) for j in joint_names]
    n = len(names)
    validate_trajectory(traj, nx=2 * n, nu=n)
    msg = Demonstration(id=str(demo_id), scene=scene_msg, joint_names=names)
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = scene_msg.header.frame_id
    trajectory = JointTrajectory(joint_names=names)
    trajectory.header.frame_id = msg.header.frame_id
    if start is None:
        trajectory.header.stamp = msg.header.stamp
    else:
        sec, nanosec = _time_parts(start)
        trajectory.header.stamp = Time(sec=sec, nanosec=nanosec)
    for k in range(traj.xs.shape[0]):
        x = traj.xs[k]
        u = traj.us[min(k, traj.horizon - 1)]
        sec, nanosec = _time_parts(k * traj.dt)
        trajectory.points.append(JointTrajectoryPoint(
            positions=x[:n].tolist(), velocities=x[n:].tolist(), effort=u.tolist(),
            time_from_start=Duration(sec=sec, nanosec=nanosec)))
    msg.trajectory = trajectory
    return msg


def demonstration_from_msg(msg) -> tuple[Trajectory, list[str], object]:
    """Return the trajectory, joint names and scene of a moirl_msgs/Demonstration, validated.

    Args:
        msg: moirl_msgs/Demonstration (or a rosbags object with the same fields).

    Returns:
        (trajectory, joint_names, scene_msg): xs (T+1, 2n) = [q, v], us (T, n) = the efforts
        of knots 0..T-1, dt from time_from_start; scene_msg is ``msg.scene`` itself.

    Raises:
        InvalidDemonstrationError: no or duplicate joint names, trajectory or scene joint
            names that differ (in number or order), a point with the wrong number of
            positions/velocities/efforts, NaN or infinite values, fewer than MIN_KNOTS
            knots, time_from_start not starting at 0 or not at a constant step.
    """
    what = f'demonstration {getattr(msg, "id", "")!r}'
    names = [str(j) for j in msg.joint_names]
    n = len(names)
    if n == 0:
        raise InvalidDemonstrationError(f'{what} has no joint names')
    if len(set(names)) != n:
        raise InvalidDemonstrationError(f'{what} repeats joint names {names}')
    traj_names = [str(j) for j in msg.trajectory.joint_names]
    if traj_names and traj_names != names:
        raise InvalidDemonstrationError(
            f'{what}: trajectory joint names {traj_names} differ from joint_names {names}')
    # The learner and the planner read q, v and u in the scene's (the robot's) joint order.
    scene_names = [str(j) for j in msg.scene.joint_names]
    if scene_names and scene_names != names:
        scene_what = f'its scene {msg.scene.name!r}'
        if len(scene_names) != n:
            raise InvalidDemonstrationError(f'{what} has {n} joints {names}; {scene_what} '
                                            f'has {len(scene_names)}: {scene_names}')
        raise InvalidDemonstrationError(
            f'{what}: joints {names} are not in the order of {scene_what}: {scene_names}')
    points = list(msg.trajectory.points)
    if len(points) < MIN_KNOTS:
        raise InvalidDemonstrationError(
            f'{what} has {len(points)} knots; at least {MIN_KNOTS} are needed')
    rows = {'positions': [], 'velocities': [], 'effort': []}
    for k, point in enumerate(points):
        for field_name, out in rows.items():
            arr = _float_array(getattr(point, field_name), what=f'{what} knot {k} {field_name}')
            if arr.size != n:
                raise InvalidDemonstrationError(
                    f'{what} knot {k} has {arr.size} {field_name} for {n} joints')
            if not np.isfinite(arr).all():
                raise InvalidDemonstrationError(
                    f'{what} knot {k} {field_name} hold NaN or infinite values')
            out.append(arr)
    t_ns = np.array([int(p.time_from_start.sec) * 1_000_000_000 + int(p.time_from_start.nanosec)
                     for p in points], dtype=float)
    if t_ns[0] != 0.0:
        raise InvalidDemonstrationError(
            f'{what}: time_from_start of knot 0 is {t_ns[0] * 1e-9} s, must be 0')
    horizon = len(points) - 1
    dt_ns = t_ns[-1] / horizon
    if dt_ns <= 0.0:
        raise InvalidDemonstrationError(
            f'{what}: time_from_start does not advance (the last knot, {horizon}, is at '
            f'{t_ns[-1] * 1e-9:g} s like knot 0)')
    if round(dt_ns) < 1:  # dt is rounded to the ns below: it would be 0
        raise InvalidDemonstrationError(
            f'{what}: time_from_start advances {dt_ns:g} ns a knot; a knot step must be at '
            'least 1 ns')
    off = np.abs(t_ns - np.arange(len(points)) * dt_ns)
    if off.max() > _KNOT_TIME_ATOL_NS + DT_RTOL * dt_ns:
        k = int(np.argmax(off))
        raise InvalidDemonstrationError(
            f'{what}: time step is not constant (knot {k} at {t_ns[k] * 1e-9:.9f} s, '
            f'expected {k * dt_ns * 1e-9:.9f} s for dt={dt_ns * 1e-9:.9f} s)')
    # Rounded to the ns the message carries, so dt = 0.01 comes back as exactly 0.01.
    dt = round(dt_ns) / 1e9
    q, v, u = (np.vstack(rows[f]) for f in ('positions', 'velocities', 'effort'))
    traj = Trajectory(xs=np.hstack([q, v]), us=u[:-1], dt=dt)
    return traj, names, msg.scene


def _checked_weights(names, values) -> tuple[list[str], np.ndarray]:
    names = [str(x) for x in names]
    vals = _float_array(values, what='weight values', error=InvalidWeightsError)
    if len(names) != vals.size:
        raise InvalidWeightsError(
            f'{len(names)} feature names but {vals.size} weight values')
    if any(not x for x in names):
        raise InvalidWeightsError('a feature name is empty')
    if len(set(names)) != len(names):
        dup = sorted({x for x in names if names.count(x) > 1})
        raise InvalidWeightsError(f'feature names repeat: {dup}')
    bad = [names[i] for i in np.flatnonzero(~np.isfinite(vals))]
    if bad:
        raise InvalidWeightsError(f'weights of {bad} are NaN or infinite')
    neg = {names[i]: float(vals[i]) for i in np.flatnonzero(vals < 0.0)}
    if neg:
        raise InvalidWeightsError(f'weights must be >= 0, got {neg}')
    return names, vals


def _check_weights_duration(duration_s: float) -> None:
    if not (math.isfinite(duration_s) and duration_s >= 0):
        raise InvalidWeightsError(f'duration_s must be finite and >= 0 (0 = unknown), got '
                                  f'{duration_s}')


def weights_to_msg(names, values, *, iteration: int, source: str, stamp=None,
                   duration_s: float = 0.0, version: int = 0, demonstration_id: str = ''):
    """Return a moirl_msgs/CostWeights, validated like :func:`weights_from_msg`.

    Args:
        names: (m,) feature names ('running/<feature>' or 'terminal/<feature>').
        values: (m,) non-negative weights.
        iteration: IRL iteration that produced them (0 if not from IRL).
        source: CostWeights.SOURCE_IRL, SOURCE_FILE or SOURCE_EXPERT.
        stamp: builtin_interfaces/Time of the header, or None for zero.
        duration_s: duration of the problem they were learned on (0 = unknown).
        version: irl_node's number of this weight vector (0 = not versioned).
        demonstration_id: the demonstration whose arrival started the learning that
            produced them ('' = none).

    Raises:
        InvalidWeightsError: lengths differ, a name is empty or repeated, a value is
            negative, NaN or infinite, or iteration or version is negative.
    """
    from moirl_msgs.msg import CostWeights

    names, vals = _checked_weights(names, values)
    for name, number in (('iteration', iteration), ('version', version)):
        if int(number) < 0:
            raise InvalidWeightsError(f'{name} must be >= 0, got {number}')
    _check_weights_duration(duration_s)
    msg = CostWeights(iteration=int(iteration), feature_names=names, values=vals.tolist(),
                      source=str(source), duration_s=float(duration_s), version=int(version),
                      demonstration_id=str(demonstration_id))
    if stamp is not None:
        msg.header.stamp = stamp
    return msg


def weights_from_msg(msg) -> dict[str, float]:
    """Return the weights of a moirl_msgs/CostWeights by feature name, validated.

    Args:
        msg: moirl_msgs/CostWeights (or a rosbags object with the same fields).

    Returns:
        {feature name: weight}, in message order.

    Raises:
        InvalidWeightsError: lengths differ, a name is empty or repeated, a value is
            negative, NaN or infinite, or duration_s is negative, NaN or infinite. (Unknown
            names are for the receiver's problem to reject: only it knows its features.)
    """
    names, vals = _checked_weights(msg.feature_names, msg.values)
    _check_weights_duration(msg.duration_s)
    return {name: float(v) for name, v in zip(names, vals)}


# =============================================================================================
# Scene message  ->  core task;  planned trajectory  ->  trajectory_msgs/JointTrajectory
# =============================================================================================


def task_from_scene_msg(msg, *, task: str = 'kuka'):
    """Return the core task of a moirl_msgs/Scene (the learner's view: no expert weights).

    Args:
        msg: moirl_msgs/Scene (or a rosbags object with the same fields).
        task: registered task name whose features and options apply (e.g. 'kuka').

    Returns:
        A :class:`moirl_ros.core.tasks.base.Task`.

    Raises:
        InvalidOptionsError: task is not an arm task.
        InvalidSceneError: the scene is malformed or impossible for the robot.
    """
    from moirl_ros.core.tasks import check_arm_task, get_task

    check_arm_task(task)
    return get_task(task, scene=scene_from_msg(msg))


def plan_to_msg(plan: Trajectory, *, joint_names, stamp=None):
    """trajectory_msgs/JointTrajectory of a planned trajectory of a fixed-base arm.

    Args:
        plan: xs (H+1, 2 nq) = [q, v], us (H, nq) torques.
        joint_names: (nq,) names.
        stamp: builtin_interfaces/Time of the plan's first knot.
    """
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    nq = len(joint_names)
    msg = JointTrajectory(joint_names=list(joint_names))
    if stamp is not None:
        msg.header.stamp = stamp
    efforts = np.vstack([plan.us, plan.us[-1:]])
    for k, (x, tau) in enumerate(zip(plan.xs, efforts)):
        sec, nanosec = _time_parts(k * plan.dt)
        msg.points.append(JointTrajectoryPoint(
            positions=x[:nq].tolist(), velocities=x[nq:].tolist(), effort=tau.tolist(),
            time_from_start=Duration(sec=sec, nanosec=nanosec)))
    return msg


def handle_to_msg(position, wxyz=None, *, frame_id: str, stamp):
    """geometry_msgs/PoseStamped of the hand-guiding handle (hand_guide's /moirl/handle).

    Args:
        position: (3,) m.
        wxyz: (4,) unit quaternion (w, x, y, z), or None: a position only (all zeros).
        frame_id: the scene's frame.
        stamp: builtin_interfaces/Time.
    """
    from geometry_msgs.msg import PoseStamped

    msg = PoseStamped()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, position)
    o = msg.pose.orientation
    o.w, o.x, o.y, o.z = (0.0,) * 4 if wxyz is None else map(float, wxyz)
    return msg
