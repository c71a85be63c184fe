"""The Kuka iiwa14 reach task with box obstacles (paper Section IV-B): 'kuka', 'kuka_changed'.

State x = (q, v) in R^14, control u = joint torques in R^7, T = 100, dt = 0.01 s. Features:

  goal              0.5 ||p_ee(q) - goal||^2
  xreg              0.5 ||x - x_start||^2
  ureg              0.5 ||u - g(q)||^2                        running only (gravity-compensated)
  obstacle_<link>   sum_boxes 0.5 min(d_box(q) - margin, 0)^2  one per wrist capsule (default)

d is the exact capsule-box signed distance of moirl_ros.core.residuals (compiled when built)
under ActivationModelQuadraticBarrier: zero beyond the activation margin. The default
(``obstacle_features='per_link'``) sums each of the last four links' terms over every box of
the scene, so the weight vector has the same 13 names in every scene (3 + 4 running, 2 + 4
terminal) and weights learned in one scene drive the arm in any other. The paper's layout,
``'per_pair'``, has one feature per (wrist capsule, box), ``obstacle_<link>_<box>``: with four
boxes 3 + 16 = 19 running and 2 + 16 = 18 terminal features, 37 in all (``moirl reproduce``
uses it for the paper's tables).

'kuka_changed' moves the obstacles into a window (four boxes framing an opening) and the goal
behind it, so that the arm must thread its wrist through the opening.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import dataclasses
import math
import os

import crocoddyl
from moirl_ros.core import residuals
from moirl_ros.core.demo import MAX_KNOTS, Trajectory, validate_trajectory
from moirl_ros.core.errors import (InvalidDemonstrationError, InvalidOptionsError,
                                   InvalidSceneError, UnknownRobotError)
from moirl_ros.core.irl.moirl import MoIrlOptions
from moirl_ros.core.ocp import Feature, FeatureOCP, Penalty
from moirl_ros.core.tasks.base import expert_weights_by_name, Task
from moirl_ros.robots import Box, load_robot, RobotModel
from moirl_ros.robots.geometry import (box_from_dict, finite_vector, load_scene_file,
                                       positive_number, scene_name, shown)
import numpy as np
import pinocchio as pin

#: SQP settings of the demonstration: tighter than the learner's (FINDINGS: <= 1e-6, or
#: relative to the cost; with weights <= 1 costs are small).
DEMO_TOL = 1e-8
DEMO_MAX_ITER = 300
#: Capsules that get obstacle features: the last four links (paper).
N_FEATURE_CAPSULES = 4
#: Layouts of the obstacle features: one per link over all boxes (scene-independent names,
#: the default), or one per (link, box) as in the paper.
OBSTACLE_FEATURES = ('per_link', 'per_pair')
#: Joint perturbation (rad, uniform) of the generalisation starts.
ROLLOUT_NOISE = 0.15
#: Weight of the joint-limit penalty per unit of max(w) (ocp.Penalty). Measured with
#: bench/bench_kuka_learn.py --joint-limit-scales over 15 expert weightings per scene:
#: success on kuka 10/15 at 10 and 30, 6/15 at 100, 9/15 at 1000 (kuka_changed 15/15 at
#: each); 10 is the fastest of them (median 0.17 s against 0.14 s without limits), and
#: every rollout kept within the limits. Without the penalty 12 of the 15 learned rollouts
#: on kuka leave a limit, by up to 0.31 rad (docs/design/joint_limits.md).
JOINT_LIMIT_SCALE = 10.0
#: The penalty's position bounds lie this far (rad) inside the robot's limits, so that
#: what a soft penalty lets through stays within them.
JOINT_LIMIT_MARGIN = 0.05
#: A demonstration may leave the joint limits by this much (rad; encoder noise, a real
#: arm's hardware limits a little beyond its URDF's); beyond it, it is refused.
DEMO_LIMIT_TOLERANCE = 0.05
#: A demonstration's joint speed may reach this multiple of the velocity limit (recorded
#: velocities overshoot, e.g. finite differences of noisy positions); beyond it, refused.
DEMO_VELOCITY_FACTOR = 1.5


@dataclasses.dataclass(frozen=True)
class KukaScene:
    """A reach scene.

    Attributes:
        name: scene name.
        robot: robot name for :func:`moirl_ros.robots.load_robot`.
        start: (nq,) start configuration (rad); the start velocity is zero.
        goal: (3,) end-effector goal (m).
        boxes: obstacle boxes.
        margin: activation margin of the obstacle features (m): zero beyond it.
        horizon: T.
        dt: s.
        expert_weights: {'running/goal': w, ...} for every feature, or None (unknown).
        obstacle_features: 'per_link' (one feature per wrist link, summed over the boxes) or
            'per_pair' (one per link and box, the paper's); see OBSTACLE_FEATURES.
    """

    name: str
    start: np.ndarray
    goal: np.ndarray
    boxes: tuple[Box, ...]
    robot: str = 'iiwa14'
    margin: float = 0.05
    horizon: int = 100
    dt: float = 0.01
    expert_weights: dict | None = None
    obstacle_features: str = 'per_link'

    def without_expert(self) -> 'KukaScene':
        """Return the same scene with the expert weights removed (what a learner may see)."""
        return dataclasses.replace(self, expert_weights=None)


# ---------------------------------------------------------------------------- parsing
def check_obstacle_features(layout) -> str:
    """Return ``layout`` if it is one of OBSTACLE_FEATURES, else raise InvalidOptionsError."""
    if layout not in OBSTACLE_FEATURES:
        raise InvalidOptionsError(f'obstacle_features must be one of {OBSTACLE_FEATURES}, got '
                                  f'{shown(layout)}')
    return layout


def feature_names(robot: RobotModel, boxes, obstacle_features: str = 'per_link'
                  ) -> tuple[str, ...]:
    """Feature order of a scene: running goal, xreg, ureg, obstacles; terminal ones but ureg.

    The obstacles are ``obstacle_<link>`` per wrist link ('per_link', whatever the boxes) or
    ``obstacle_<link>_<box>`` per link and box ('per_pair').
    """
    capsules = robot.capsules[-N_FEATURE_CAPSULES:]
    if check_obstacle_features(obstacle_features) == 'per_link':
        obstacles = [f'obstacle_{c.link}' for c in capsules]
    else:
        obstacles = [f'obstacle_{c.link}_{b.name}' for c in capsules for b in boxes]
    return tuple(f'running/{n}' for n in ['goal', 'xreg', 'ureg'] + obstacles) + tuple(
        f'terminal/{n}' for n in ['goal', 'xreg'] + obstacles)


def _expand_weights(ew, names: tuple[str, ...]) -> dict:
    """Expand weights by phase to weights by name.

    {'running': {'goal': .., 'obstacle': ..}, 'terminal': {..}} -> {'running/goal': ..}.

    'obstacle' sets every obstacle feature of its phase that is not given explicitly. A flat
    {'running/goal': ..} mapping is accepted too.
    """
    if not isinstance(ew, Mapping):
        raise InvalidSceneError(f'expert_weights must be a mapping, got {shown(ew)}')
    if set(ew) <= {'running', 'terminal'}:
        out = {}
        for phase in ('running', 'terminal'):
            given = ew.get(phase) or {}
            if not isinstance(given, Mapping):
                raise InvalidSceneError(f'expert_weights {phase} must be a mapping, got '
                                        f'{shown(given)}')
            given = dict(given)
            shared = given.pop('obstacle', None)
            for n in names:
                ph, short = n.split('/', 1)
                if ph == phase and short.startswith('obstacle_'):
                    given.setdefault(short, shared)
            out.update({f'{phase}/{k}': v for k, v in given.items()})
    else:
        out = dict(ew)
    return expert_weights_by_name(out, names)


_SCENE_KEYS = {'name', 'robot', 'robot_name', 'frame_id', 'goal', 'start', 'q0',
               'start_configuration', 'boxes', 'obstacles', 'margin', 'horizon', 'dt',
               'expert_weights', 'obstacle_features'}


def scene_from_dict(data, *, name: str = 'kuka') -> KukaScene:
    """Build and validate a scene from the YAML layout (config/kuka.yaml).

    The geometry keys are those of sim_bridge/scene.py (goal, start, boxes with position and
    size or half_extents, quaternion w x y z or rpy), so one file serves both.

    Raises:
        InvalidSceneError: naming the offending field; see :func:`check_scene` for the
            physical checks (obstacle in the base, goal out of reach, start in collision).
    """
    if not isinstance(data, Mapping):
        raise InvalidSceneError(f'a scene must be a mapping, got {type(data).__name__}')
    unknown = sorted(set(data) - _SCENE_KEYS, key=str)     # YAML keys: not only strings
    if unknown:
        raise InvalidSceneError(f'unknown scene keys {shown(unknown)}; known '
                                f'{sorted(_SCENE_KEYS)}')
    robot_name = scene_name(data.get('robot', data.get('robot_name', 'iiwa14')), 'robot')
    try:
        robot = load_robot(robot_name)
    except UnknownRobotError as exc:
        raise InvalidSceneError(str(exc)) from exc
    start = next((data[k] for k in ('start', 'q0', 'start_configuration') if k in data), None)
    q0 = robot.q_home.copy() if start is None else finite_vector(
        start, robot.nq, f'start configuration ({", ".join(robot.joint_names)})')
    if 'goal' not in data:
        raise InvalidSceneError('scene is missing the end-effector goal')
    boxes_data = data.get('boxes', data.get('obstacles', []))
    if not isinstance(boxes_data, (list, tuple)):
        raise InvalidSceneError(f'boxes must be a list, got {shown(boxes_data)}')
    boxes = tuple(box_from_dict(i, b) for i, b in enumerate(boxes_data))
    horizon = data.get('horizon', 100)
    # MAX_KNOTS: each knot has its own Pinocchio and cost data, so a typo'd horizon would
    # exhaust memory.
    if not isinstance(horizon, int) or not 2 <= horizon <= MAX_KNOTS:
        raise InvalidSceneError(f'horizon must be an integer in [2, {MAX_KNOTS}], got '
                                f'{shown(horizon)} (a problem takes about 0.34 MB a knot)')
    layout = data.get('obstacle_features', 'per_link')
    if layout not in OBSTACLE_FEATURES:
        raise InvalidSceneError(f'obstacle_features must be one of {OBSTACLE_FEATURES}, got '
                                f'{shown(layout)}')
    scene = KukaScene(name=scene_name(data.get('name', name)), robot=robot.name, start=q0,
                      goal=finite_vector(data['goal'], 3, 'goal'), boxes=boxes,
                      margin=positive_number(data.get('margin', 0.05), 'margin'), horizon=horizon,
                      dt=positive_number(data.get('dt', 0.01), 'dt'), obstacle_features=layout)
    if data.get('expert_weights') is not None:
        scene = dataclasses.replace(scene, expert_weights=_expand_weights(
            data['expert_weights'], feature_names(robot, boxes, layout)))
    check_scene(scene, robot)
    return scene


def scene_from_yaml(path) -> KukaScene:
    """Load a scene file. Raises InvalidSceneError if unreadable or malformed."""
    return load_scene_file(path, scene_from_dict)


def scene_to_dict(scene: KukaScene) -> dict:
    """Return the YAML layout (inverse of scene_from_dict)."""
    data = {'name': scene.name, 'robot': scene.robot, 'start': scene.start.tolist(),
            'goal': scene.goal.tolist(), 'margin': scene.margin, 'horizon': scene.horizon,
            'dt': scene.dt,
            'boxes': [{'name': b.name, 'position': b.position.tolist(),
                       'size': (2.0 * b.half_extents).tolist(),
                       'quaternion': b.quaternion_wxyz.tolist()} for b in scene.boxes]}
    if scene.obstacle_features != 'per_link':
        data['obstacle_features'] = scene.obstacle_features
    if scene.expert_weights is not None:
        data['expert_weights'] = dict(scene.expert_weights)
    return data


# ---------------------------------------------------------------------------- geometry
def _capsule_box_distances(robot: RobotModel, data: pin.Data, boxes, capsules) -> np.ndarray:
    """(len(capsules), len(boxes)) signed distances at the kinematics held in data (m)."""
    dist_fn = (residuals._native.segment_box_distance if residuals.native_available()
               else residuals.segment_box_distance)
    out = np.empty((len(capsules), len(boxes)))
    for i, cap in enumerate(capsules):
        a, b = cap.segment(data.oMi[cap.parent_joint])
        for j, box in enumerate(boxes):
            R, c = box.rotation, box.position
            out[i, j] = dist_fn(R.T @ (a - c), R.T @ (b - c), box.half_extents)[0] - cap.radius
    return out


def arm_reach(robot: RobotModel) -> tuple[np.ndarray, float]:
    """Shoulder position (first joint whose origin moves the arm, world, m) and the reach (m).

    The reach is the sum of the joint offsets from the second joint to the end-effector, an
    upper bound of how far the end effector gets from the shoulder.
    """
    model = robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, robot.q_home)
    shoulder = data.oMi[2].translation.copy() if model.njoints > 2 else np.zeros(3)
    reach = sum(np.linalg.norm(model.jointPlacements[j].translation)
                for j in range(3, model.njoints))
    frame = model.frames[robot.ee_frame_id]
    return shoulder, float(reach + np.linalg.norm(frame.placement.translation))


def check_scene(scene: KukaScene, robot: RobotModel | None = None) -> None:
    """Physical checks of a scene.

    Raises:
        InvalidSceneError: an obstacle intersects the robot's base (the capsules that joint 1
            cannot move away), the goal is out of reach or below the floor, the start is
            outside the joint limits or in collision, or box names repeat.
    """
    robot = robot or load_robot(scene.robot)
    check_obstacles(robot, scene.boxes, scene.start, goal=scene.goal)


def check_obstacles(robot: RobotModel, boxes: Sequence[Box], start: np.ndarray, *,
                    goal: np.ndarray | None = None) -> None:
    """Check the boxes and the start of a scene against the robot, and its goal if it has one.

    A scene without a goal (sim_node simulating the robot among boxes) gets the same checks
    but those of the goal.

    Args:
        robot: the robot model.
        boxes: the obstacle boxes.
        start: (nq,) start configuration (rad).
        goal: (3,) end-effector goal (m), or None.

    Raises:
        InvalidSceneError: as :func:`check_scene`.
    """
    model = robot.model
    names = [b.name for b in boxes]
    if len(set(names)) != len(names):
        raise InvalidSceneError(f'duplicate box names in {names}')
    data = model.createData()
    pin.framesForwardKinematics(model, data, start)
    # Base: the fixed capsule (joint 0) and the first link's, which joint 1 only spins.
    base = [c for c in robot.capsules if c.parent_joint in (0, 1)]
    d_base = _capsule_box_distances(robot, data, boxes, base)
    for j, box in enumerate(boxes):
        if (d_base[:, j] < 0).any():
            raise InvalidSceneError(
                f'obstacle {box.name!r} at {box.position.tolist()} is inside the robot base '
                f'({", ".join(c.link for c, d in zip(base, d_base[:, j]) if d < 0)})')
    if goal is not None:
        shoulder, reach = arm_reach(robot)
        dist = float(np.linalg.norm(goal - shoulder))
        if dist > reach:
            raise InvalidSceneError(
                f'goal {goal.tolist()} is out of reach: {dist:.3f} m from the shoulder, '
                f'the arm reaches {reach:.3f} m')
        if goal[2] < 0.0:
            raise InvalidSceneError(f'goal {goal.tolist()} is below the floor (z < 0)')
    if problem := robot.joint_limit_problem(start):
        raise InvalidSceneError(f'start configuration is outside the joint limits: {problem}')
    d_all = _capsule_box_distances(robot, data, boxes, robot.capsules)
    if (d_all < 0).any():
        i, j = np.argwhere(d_all < 0)[0]
        raise InvalidSceneError(f'start configuration collides: {robot.capsules[i].link} '
                                f'with obstacle {boxes[j].name!r}')
    if goal is not None:
        for box in boxes:
            if np.all(np.abs(box.rotation.T @ (goal - box.position)) <= box.half_extents):
                raise InvalidSceneError(f'goal {goal.tolist()} is inside obstacle '
                                        f'{box.name!r}')


# ---------------------------------------------------------------------------- MO-IRL presets
#: The paper's Kuka setting (Sec. IV-B): bounds 1 >= w >= 0, L = 1, N = 1, no
#: regularisation, on top of the paper-literal method (dw > -w, raw merits, 10 trials).
PAPER_IRL_OPTIONS = MoIrlOptions.paper(n_subsets=1, l1=0.0, l2=0.0, upper_bound=1.0)

#: The measured best on the Kuka (bench/bench_kuka_learn.py; 5 expert weightings per scene:
#: 3/5 and 5/5 successes against 0/5 and 0/5 for PAPER_IRL_OPTIONS, 10/15 and 15/15 against
#: 0/15 and 0/15 over 15; success includes keeping within the joint limits). The paper's L = 1,
#: N = 1, no regularisation, plus: a weight grows at most 4x and shrinks at most 25 % per
#: step, no upper bound (the OC ignores the scale of w, the bound pins goal weights at 1);
#: merits on per-feature normalised values; stop on a cost gap in [0, 1 %) (a negative gap
#: is a worse local minimum than the demonstration, e.g. through the pillar); a weight's
#: step range halves when its step changes sign; obstacle pairs the demonstration and the
#: samples never activated get the largest learned obstacle weight (without it 3/5 and
#: cold rollouts through the pillar); 4 step-size trials (alpha = 1/64 after them; the 5th
#: to 10th never produced an accepted step, only 6 more OC solves). Checked again with the
#: joint limits over 15 weightings per scene (bench/bench_kuka_learn.py --experts 15
#: --preset-ablation): each change alone does no better (kuka /
#: kuka_changed: no prior 9/15 and 15/15, growth x2 9/15 and 15/15, no sign-flip damping
#: 9/15 and 13/15, shrink at most 50 % 7/15 and 15/15; a two-sided gap stop and 10 trials
#: tie at 10/15 and 15/15). The stall test (K = 4 iterations, 15 %; docs/learning_stop.md)
#: ends learning from a take that is no optimum (a recorded or warped one keeps a cost gap of
#: 5-10 %): chosen on 2 recorded and 12 warped takes (caps at 30: 7/14 -> 0/14, all usable)
#: and on the 30 expert weightings above (it cut none short of a usable cost).
DEFAULT_IRL_OPTIONS = MoIrlOptions(
    window=1, n_subsets=1, l1=0.0, l2=0.0, max_growth=4.0, shrink_floor=0.75,
    upper_bound=None, sign_flip_damping=True, normalize_merits=True, cost_gap_tol=1e-2,
    cost_gap_one_sided=True, unidentified_prior='family_max', max_trials=4, stall_window=4,
    stall_tol=0.15)


def _knots(n: int) -> str:
    return f'{n} knot' + ('' if n == 1 else 's')


def demonstration_limit_problem(robot: RobotModel, traj: Trajectory) -> str | None:
    """Say how a demonstration leaves the robot's limits, or return None if it keeps them.

    A knot may leave the joint limits by up to DEMO_LIMIT_TOLERANCE and move up to
    DEMO_VELOCITY_FACTOR x the velocity limits (a real arm's encoders and a soft stop do);
    beyond, the first such knot and its joints are named.

    Args:
        robot: the robot model.
        traj: the demonstration; xs (T+1, 2 nq) = [q, v].
    """
    nq = robot.model.nq
    q, v = traj.xs[:, :nq], traj.xs[:, nq:]
    outside = np.flatnonzero(robot.outside_position_limits(
        q, tolerance=DEMO_LIMIT_TOLERANCE).any(axis=1))
    if outside.size:
        k = int(outside[0])
        problem = robot.joint_limit_problem(q[k], tolerance=DEMO_LIMIT_TOLERANCE)
        return (f'demonstration leaves the joint limits by more than {DEMO_LIMIT_TOLERANCE:g} '
                f'rad in {_knots(outside.size)}, first at knot {k} (t = {k * traj.dt:.3f} s): '
                f'{problem}')
    limit = robot.model.velocityLimit
    top = DEMO_VELOCITY_FACTOR * limit
    fast = np.flatnonzero((np.abs(v) > top).any(axis=1))
    if fast.size:
        k = int(fast[0])
        joints = ', '.join(f'{robot.joint_names[j]} {v[k, j]:g} rad/s (limit {limit[j]:.4g})'
                           for j in np.flatnonzero(np.abs(v[k]) > top))
        return (f'demonstration moves faster than {DEMO_VELOCITY_FACTOR:g} x the velocity '
                f'limits in {_knots(fast.size)}, first at knot {k} (t = {k * traj.dt:.3f} s): '
                f'{joints}')
    return None


# ---------------------------------------------------------------------------- the task
class KukaTask(Task):
    """A reach scene as a Task.

    Args:
        scene: the scene; its expert_weights may be None for a learner-only task.
        name: registry name (default the scene's).
        residual: capsule-box residual backend, 'auto' | 'native' | 'python'.
        joint_limits: weight of the joint-limit penalty per unit of max(w); None leaves the
            limits out of the problem, as the paper does.
    """

    demo_tol = DEMO_TOL
    demo_max_iter = DEMO_MAX_ITER

    goal_tolerance = 0.02

    def __init__(self, scene: KukaScene, *, name: str | None = None, residual: str = 'auto',
                 joint_limits: float | None = JOINT_LIMIT_SCALE):
        if residual not in residuals.BACKENDS:
            raise InvalidOptionsError(f'unknown residual backend {residual!r}; use one of '
                                      f'{residuals.BACKENDS}')
        if joint_limits is not None and not (math.isfinite(joint_limits) and joint_limits > 0):
            raise InvalidOptionsError(f'joint_limits must be > 0 or None, got {joint_limits}')
        self.scene = scene
        self.name = name or scene.name
        self.residual = residual
        self.joint_limits = joint_limits
        self.robot = load_robot(scene.robot)
        check_scene(scene, self.robot)
        self.model = self.robot.model
        self.nq = self.model.nq
        self.obstacle_features = scene.obstacle_features
        self.feature_names = feature_names(self.robot, scene.boxes, scene.obstacle_features)
        self.expert_weights = (None if scene.expert_weights is None else
                               np.array([scene.expert_weights[n] for n in self.feature_names]))
        self._demo: Trajectory | None = None
        self._data = self.model.createData()

    @property
    def duration_s(self) -> float:
        """The task duration T dt (s): the time the weights trade running against terminal."""
        return self.scene.horizon * self.scene.dt

    @property
    def x0(self) -> np.ndarray:
        """(2 nq,) start state: the scene's start configuration at rest."""
        return np.concatenate([self.scene.start, np.zeros(self.model.nv)])

    @property
    def feature_capsules(self):
        """The capsules that have obstacle features (the last four links)."""
        return self.robot.capsules[-N_FEATURE_CAPSULES:]

    def make_ocp(self, *, x0=None, horizon: int | None = None,
                 dt: float | None = None) -> FeatureOCP:
        """Return a new FeatureOCP of the scene with neutral weights (all 1).

        Args:
            x0: (2 nq,) start state; default :attr:`x0`.
            horizon: T; default the scene's (an MPC may use a shorter one).
            dt: knot spacing (s); default the scene's. Running features are dt-scaled
                integrals (eq. 'feat'), so horizon * dt fixed keeps the weights' meaning.
        """
        sc = self.scene
        state = crocoddyl.StateMultibody(self.model)
        actuation = crocoddyl.ActuationModelFull(state)
        nu = actuation.nu
        ee = self.robot.ee_frame_id
        x_start = self.x0
        # Zero beyond the margin, 0.5 (d - margin)^2 inside it; 1e10: no upper bound (an
        # infinite bound would put inf - inf in crocoddyl's bound arithmetic).
        bounds = crocoddyl.ActivationBounds(np.array([sc.margin]), np.array([1e10]))

        def features(terminal: bool):
            feats = [
                Feature('goal', crocoddyl.CostModelResidual(
                    state, crocoddyl.ResidualModelFrameTranslation(state, ee, sc.goal, nu))),
                Feature('xreg', crocoddyl.CostModelResidual(
                    state, crocoddyl.ResidualModelState(state, x_start, nu)))]
            if not terminal:
                feats.append(Feature('ureg', crocoddyl.CostModelResidual(
                    state, crocoddyl.ResidualModelControlGrav(state, nu))))
            for cap in self.feature_capsules:
                pairs = [crocoddyl.CostModelResidual(
                    state, crocoddyl.ActivationModelQuadraticBarrier(bounds),
                    residuals.capsule_box_residual(state, cap, box, nu=nu,
                                                   backend=self.residual))
                         for box in sc.boxes]
                # unit: one knot at one obstacle's surface, 0.5 margin^2.
                unit = 0.5 * sc.margin ** 2
                if sc.obstacle_features == 'per_link':
                    # One weight for the link's terms of every box: the sum is the feature.
                    feats.append(Feature(f'obstacle_{cap.link}', tuple(pairs), unit=unit))
                else:
                    feats += [Feature(f'obstacle_{cap.link}_{box.name}', cost, unit=unit)
                              for box, cost in zip(sc.boxes, pairs)]
            return feats

        def make_differential(costs):
            return crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs)

        penalties = () if self.joint_limits is None else (self._joint_limit_penalty(state, nu),)
        ocp = FeatureOCP(state=state, nu=nu, x0=self.x0 if x0 is None else x0,
                         horizon=sc.horizon if horizon is None else int(horizon),
                         dt=sc.dt if dt is None else float(dt),
                         running=features(False), terminal=features(True),
                         make_differential=make_differential, penalties=penalties)
        return ocp

    def _joint_limit_penalty(self, state, nu: int) -> Penalty:
        """Return the joint limits as a quadratic barrier on the state.

        Position limits (JOINT_LIMIT_MARGIN inside) and velocity limits: zero inside, 0.5
        (excess)^2 outside.
        """
        m = self.model
        if m.nq != m.nv:
            raise InvalidSceneError(
                f'robot {self.robot.name!r} has joints whose configuration is not an angle '
                f'(nq {m.nq} != nv {m.nv}): its joint limits cannot be bounds on the state; '
                'use joint_limits=None')
        big = 1e10      # for unlimited joints; inf - inf would enter crocoddyl's bounds
        lo = np.concatenate([np.maximum(m.lowerPositionLimit + JOINT_LIMIT_MARGIN, -big),
                             np.maximum(-m.velocityLimit, -big)])
        hi = np.concatenate([np.minimum(m.upperPositionLimit - JOINT_LIMIT_MARGIN, big),
                             np.minimum(m.velocityLimit, big)])
        act = crocoddyl.ActivationModelQuadraticBarrier(crocoddyl.ActivationBounds(lo, hi))
        # r = x - 0: the difference from the neutral state, of revolute and prismatic joints.
        res = crocoddyl.ResidualModelState(state, state.zero(), nu)
        return Penalty('joint_limits', crocoddyl.CostModelResidual(state, act, res),
                       scale=float(self.joint_limits))

    def check_demonstration(self, traj: Trajectory, *, any_horizon: bool = False) -> Trajectory:
        """Validate a demonstration against the robot and the problem.

        Args:
            traj: the demonstration.
            any_horizon: accept any length (a recorded demonstration defines its own T).

        Raises:
            InvalidDemonstrationError: the joint count does not match the robot (named), a
                knot leaves the joint limits by more than DEMO_LIMIT_TOLERANCE or moves
                faster than DEMO_VELOCITY_FACTOR x the velocity limits (the first such knot,
                its joints named), or any problem :func:`validate_trajectory` finds (dt, T,
                NaN).
        """
        if not isinstance(traj, Trajectory):
            raise InvalidDemonstrationError(f'expected a Trajectory, got {type(traj).__name__}')
        nx = 2 * self.nq
        if traj.xs.shape[1] != nx or traj.us.shape[1] != self.model.nv:
            raise InvalidDemonstrationError(
                f'demonstration has {traj.xs.shape[1]} state values and {traj.us.shape[1]} '
                f'controls, i.e. {traj.xs.shape[1] / 2:g} joints; robot {self.robot.name!r} has '
                f'{self.nq} joints ({", ".join(self.robot.joint_names)}): expected '
                f'{nx} state values (q, v) and {self.model.nv} torques')
        traj = validate_trajectory(traj, nx=nx, nu=self.model.nv, dt=self.scene.dt,
                                   horizon=None if any_horizon else self.scene.horizon)
        problem = demonstration_limit_problem(self.robot, traj)
        if problem:
            raise InvalidDemonstrationError(problem)
        return traj

    def irl_options(self, variant: str = 'default') -> MoIrlOptions:
        """Return MO-IRL options: 'default' or 'paper'.

        'default' is DEFAULT_IRL_OPTIONS, the measured best; 'paper' is PAPER_IRL_OPTIONS, the
        paper's Kuka setting.

        Raises:
            InvalidOptionsError: unknown variant.
        """
        super().irl_options(variant)                    # validates the name
        return DEFAULT_IRL_OPTIONS if variant == 'default' else PAPER_IRL_OPTIONS

    def ee_positions(self, traj: Trajectory) -> np.ndarray:
        """(T+1, 3) end-effector positions (m)."""
        out = np.empty((traj.xs.shape[0], 3))
        for k, x in enumerate(traj.xs):
            pin.framesForwardKinematics(self.model, self._data, x[:self.nq])
            out[k] = self._data.oMf[self.robot.ee_frame_id].translation
        return out

    def goal_distance(self, traj: Trajectory) -> float:
        pin.framesForwardKinematics(self.model, self._data, traj.xs[-1, :self.nq])
        return float(np.linalg.norm(self._data.oMf[self.robot.ee_frame_id].translation
                                    - self.scene.goal))

    def clearance(self, traj: Trajectory) -> np.ndarray:
        """(T+1, n_capsules, n_boxes) signed capsule-box distances of every knot (m)."""
        out = np.empty((traj.xs.shape[0], len(self.robot.capsules), len(self.scene.boxes)))
        for k, x in enumerate(traj.xs):
            pin.forwardKinematics(self.model, self._data, x[:self.nq])
            out[k] = _capsule_box_distances(self.robot, self._data, self.scene.boxes,
                                            self.robot.capsules)
        return out

    def limit_violation(self, traj: Trajectory) -> float:
        q = traj.xs[:, :self.nq]
        excess = np.maximum(q - self.model.upperPositionLimit,
                            self.model.lowerPositionLimit - q)
        return float(max(excess.max(), 0.0))

    def collisions(self, traj: Trajectory) -> int:
        """Knots where any link capsule penetrates any box."""
        if not self.scene.boxes:
            return 0
        return int((self.clearance(traj) < 0).any(axis=(1, 2)).sum())

    def rollout_starts(self, rng: np.random.Generator, n: int) -> list[np.ndarray]:
        """Return n starts: the start configuration perturbed by up to ROLLOUT_NOISE rad per joint.

        They are inside the limits and collision-free, at rest.
        """
        lo, hi = self.model.lowerPositionLimit, self.model.upperPositionLimit
        starts: list[np.ndarray] = []
        for _ in range(1000 * max(n, 1)):
            if len(starts) == n:
                break
            q = np.clip(self.scene.start + rng.uniform(-ROLLOUT_NOISE, ROLLOUT_NOISE, self.nq),
                        lo, hi)
            pin.forwardKinematics(self.model, self._data, q)
            d = _capsule_box_distances(self.robot, self._data, self.scene.boxes,
                                       self.robot.capsules)
            if d.size and d.min() < self.scene.margin:
                continue
            starts.append(np.concatenate([q, np.zeros(self.model.nv)]))
        if len(starts) < n:
            raise InvalidSceneError(f'could not draw {n} collision-free starts around the start')
        return starts


# ---------------------------------------------------------------------------- built-ins
def _weights(goal, xreg, ureg, obstacle, t_goal, t_xreg, t_obstacle) -> dict:
    return {'running': {'goal': goal, 'xreg': xreg, 'ureg': ureg, 'obstacle': obstacle},
            'terminal': {'goal': t_goal, 'xreg': t_xreg, 'obstacle': t_obstacle}}


#: Expert weights within the paper's bounds 0 <= w <= 1.
EXPERT = _weights(goal=1e-2, xreg=1e-3, ureg=1e-4, obstacle=1.0,
                  t_goal=1.0, t_xreg=1e-3, t_obstacle=1.0)

#: Start: end effector front right at (0.45, -0.35, 0.45), elbow up, wrist bent down.
_START = [-0.66, 0.41, 0.0, 1.97, 0.0, -0.78, 0.0]

SCENES = {
    # The end effector swings from front right to front left (joint 1 turns ~1.3 rad); the
    # direct arc runs through a pillar, a beam overhead limits going over it, a block and a
    # shelf sit near the goal.
    'kuka': {
        'name': 'kuka', 'start': _START, 'goal': [0.45, 0.35, 0.45], 'margin': 0.05,
        'boxes': [{'name': 'pillar', 'position': [0.55, 0.0, 0.25], 'size': [0.12, 0.12, 0.5]},
                  {'name': 'beam', 'position': [0.45, 0.0, 0.85], 'size': [0.3, 0.4, 0.06]},
                  {'name': 'block', 'position': [0.75, 0.25, 0.35], 'size': [0.15, 0.15, 0.3]},
                  {'name': 'shelf', 'position': [0.45, 0.4, 0.25], 'size': [0.2, 0.2, 0.1]}],
        'expert_weights': EXPERT},
    # A wall in the plane y = 0 with a slot (sill below, lintel above, a post outside) and a
    # box behind it: the goal moved so the wrist must thread through the slot.
    'kuka_changed': {
        'name': 'kuka_changed', 'start': _START, 'goal': [0.5, 0.3, 0.5], 'margin': 0.05,
        'boxes': [{'name': 'sill', 'position': [0.55, 0.0, 0.175], 'size': [0.6, 0.06, 0.35]},
                  {'name': 'lintel', 'position': [0.6, 0.0, 0.8], 'size': [0.5, 0.06, 0.2]},
                  {'name': 'post', 'position': [0.85, 0.0, 0.5], 'size': [0.1, 0.06, 0.7]},
                  {'name': 'back', 'position': [0.75, 0.45, 0.5], 'size': [0.1, 0.2, 0.4]}],
        'expert_weights': EXPERT},
}


def builtin_scene(name: str, *, obstacle_features: str = 'per_link') -> KukaScene:
    """Return a built-in scene (a key of SCENES) with the given obstacle feature layout."""
    if name not in SCENES:
        raise InvalidSceneError(f'unknown Kuka scene {name!r}; known {list(SCENES)}')
    return scene_from_dict(dict(SCENES[name],
                                obstacle_features=check_obstacle_features(obstacle_features)))


def scene_from_spec(spec, *, name: str | None = None) -> KukaScene:
    """Return a learner-side scene (no expert weights) from an object like a SceneSpec.

    The object has the attributes of moirl_ros.conversions.SceneSpec: name, robot_name,
    boxes, goal, start and optionally joint_names (which, if given, must be the robot's, in
    its order).
    """
    if spec.goal is None:
        raise InvalidSceneError('the scene has no goal: the reach task needs one')
    scene = KukaScene(name=name or spec.name or 'kuka', robot=spec.robot_name,
                      start=np.asarray(spec.start, dtype=float), goal=np.asarray(spec.goal),
                      boxes=tuple(spec.boxes))
    robot = load_robot(scene.robot)
    if scene.start.shape != (robot.nq,):
        raise InvalidSceneError(f'start has {scene.start.size} values, robot {robot.name!r} '
                                f'has {robot.nq} joints')
    names = tuple(getattr(spec, 'joint_names', ()))
    # start (and every demonstration of the scene) is read in the robot's joint order.
    if names and (problem := robot.joint_order_problem(names)):
        raise InvalidSceneError(f'scene {spec.name or scene.name!r}: {problem}')
    check_scene(scene, robot)
    return scene


def make_task(name: str, *, scene=None, residual: str = 'auto',
              joint_limits: float | None = JOINT_LIMIT_SCALE,
              obstacle_features: str | None = None) -> KukaTask:
    """Registry hook: 'kuka' | 'kuka_changed'.

    Args:
        name: registry name; picks the built-in scene when ``scene`` is None.
        scene: a KukaScene, a YAML path, a mapping in the YAML layout, or a SceneSpec.
        residual: capsule-box residual backend, 'auto' | 'native' | 'python'.
        joint_limits: see :class:`KukaTask`.
        obstacle_features: 'per_link' or 'per_pair' (OBSTACLE_FEATURES); None keeps the
            scene's (a scene file's ``obstacle_features``, else 'per_link').

    Raises:
        InvalidOptionsError: unknown obstacle_features, or a KukaScene whose expert weights
            are of the other layout.
    """
    layout = None if obstacle_features is None else check_obstacle_features(obstacle_features)

    def with_layout(data, **kw):
        return scene_from_dict(data if layout is None else dict(data, obstacle_features=layout),
                               **kw)
    if scene is None:
        scene = builtin_scene(name, obstacle_features=layout or 'per_link')
    elif isinstance(scene, Mapping):
        scene = with_layout(scene, name=name)
    elif isinstance(scene, (str, os.PathLike)):
        scene = load_scene_file(scene, with_layout)
    elif not isinstance(scene, KukaScene):
        scene = scene_from_spec(scene, name=name)
        if layout is not None:
            scene = dataclasses.replace(scene, obstacle_features=layout)
    elif layout is not None and layout != scene.obstacle_features:
        if scene.expert_weights is not None:
            raise InvalidOptionsError(
                f'obstacle_features {layout!r}: scene {scene.name!r} has expert weights of '
                f'its {scene.obstacle_features!r} features; give the scene as a mapping or '
                'file to expand them anew')
        scene = dataclasses.replace(scene, obstacle_features=layout)
    return KukaTask(scene, name=name, residual=residual, joint_limits=joint_limits)
