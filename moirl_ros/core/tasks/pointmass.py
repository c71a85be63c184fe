"""The point-mass tasks of the paper (Section IV-A): PM1, PM2, PM3.

A 2-D point mass (Pinocchio model with two prismatic joints, no gravity, state
x = (px, py, vx, vy), control u = force) reaches a goal around circular obstacles.
Features (Crocoddyl, all compiled):
  goal      0.5 ||x - (goal, 0, 0)||^2        distance to the goal and velocity
  xreg      0.5 ||x - (start, 0, 0)||^2       state regularisation about the start
  ureg      0.5 ||u||^2                        running only
  obstacle_i 0.5 (||p - c_i|| - (r_i + l_i))^2 inside the activation margin, else 0

With ``obstacle_features='summed'`` the discs' terms are one feature, ``obstacle``, their sum:
the same names in every scene, so weights learned in one scene apply in another
(``moirl generalize``); the default, as in the paper, is one feature per disc.
"""

from __future__ import annotations

import dataclasses
import math

import crocoddyl
from moirl_ros.core.demo import MAX_KNOTS, Trajectory
from moirl_ros.core.errors import InvalidSceneError
from moirl_ros.core.ocp import Feature, FeatureOCP
from moirl_ros.core.tasks.base import expert_weights_by_name, Task
from moirl_ros.robots.geometry import (finite_vector, load_scene_file, positive_number,
                                       scene_name, shown)
import numpy as np
import pinocchio as pin

#: SQP tolerance of the demonstration: tighter than the learner's (FINDINGS: the
#: demonstration should be solved to <= 1e-6).
DEMO_TOL = 1e-8
DEMO_MAX_ITER = 500
#: Layouts of the obstacle features: one per disc (the paper's) or one summed over the discs.
OBSTACLE_FEATURES = ('per_obstacle', 'summed')


@dataclasses.dataclass(frozen=True)
class Obstacle:
    """A disc: centre (2,) in m, radius in m, activation margin l in m."""

    centre: tuple[float, float]
    radius: float
    margin: float


@dataclasses.dataclass(frozen=True)
class PointMassScene:
    """A point-mass scene.

    Attributes:
        name: scene name.
        start: (2,) start position, m.
        goal: (2,) goal position, m.
        obstacles: the discs.
        duration: s; T = round(duration / dt).
        dt: s.
        mass: kg.
        expert_weights: {'running/goal': w, ...} for every feature, or None (unknown).
        rollout_box: (xmin, xmax, ymin, ymax) where generalisation starts are drawn.
        obstacle_features: 'per_obstacle' (obstacle_i) or 'summed' (one 'obstacle').
    """

    name: str
    start: tuple[float, float]
    goal: tuple[float, float]
    obstacles: tuple[Obstacle, ...]
    duration: float
    dt: float = 0.05
    mass: float = 1.0
    expert_weights: dict | None = None
    rollout_box: tuple[float, float, float, float] = (-1.0, 2.0, 1.0, 9.0)
    obstacle_features: str = 'per_obstacle'

    @property
    def horizon(self) -> int:
        return int(round(self.duration / self.dt))

    def feature_names(self) -> tuple[str, ...]:
        obs = (['obstacle'] if self.obstacle_features == 'summed'
               else [f'obstacle_{i}' for i in range(len(self.obstacles))])
        return tuple(f'running/{n}' for n in ['goal', 'xreg', 'ureg'] + obs) + tuple(
            f'terminal/{n}' for n in ['goal', 'xreg'] + obs)

    def without_expert(self) -> 'PointMassScene':
        """Return the same scene with the expert weights removed (what a learner may see)."""
        return dataclasses.replace(self, expert_weights=None)

    # ------------------------------------------------------------------ (de)serialise
    @classmethod
    def from_dict(cls, data: dict, *, name: str | None = None) -> 'PointMassScene':
        """Build and validate a scene from the YAML layout (see config/pm1.yaml).

        Raises:
            InvalidSceneError: naming the offending field.
        """
        if not isinstance(data, dict):
            raise InvalidSceneError(f'a scene must be a mapping, got {type(data).__name__}')
        known = {'name', 'start', 'goal', 'obstacles', 'duration', 'dt', 'mass',
                 'expert_weights', 'rollout_box', 'obstacle_features'}
        unknown = sorted(set(data) - known, key=str)     # YAML keys: not only strings
        if unknown:
            raise InvalidSceneError(f'unknown scene keys {unknown}; known {sorted(known)}')
        for key in ('start', 'goal', 'obstacles', 'duration'):
            if key not in data:
                raise InvalidSceneError(f'scene is missing {key!r}')

        def vec(key, value, n):
            return tuple(float(v) for v in finite_vector(value, n, key))

        obstacles = []
        if not isinstance(data['obstacles'], (list, tuple)):
            raise InvalidSceneError('obstacles must be a list')
        for i, ob in enumerate(data['obstacles']):
            if not isinstance(ob, dict) or set(ob) != {'centre', 'radius', 'margin'}:
                raise InvalidSceneError(
                    f'obstacle {i} needs exactly the keys centre, radius, margin: {shown(ob)}')
            obstacles.append(Obstacle(
                centre=vec(f'obstacle {i} centre', ob['centre'], 2),
                radius=positive_number(ob['radius'], f'obstacle {i} radius'),
                margin=positive_number(ob['margin'], f'obstacle {i} margin')))
        dt = positive_number(data.get('dt', 0.05), 'dt')
        duration = positive_number(data['duration'], 'duration')
        if duration / dt < 2:
            raise InvalidSceneError(f'duration {duration} s at dt {dt} s gives < 3 knots')
        if duration / dt > MAX_KNOTS:
            # Every knot has its own problem data: a typo'd duration would exhaust memory.
            raise InvalidSceneError(f'duration {duration:g} s at dt {dt:g} s gives '
                                    f'{duration / dt:.0f} knots; at most {MAX_KNOTS} are '
                                    'allowed')
        layout = data.get('obstacle_features', 'per_obstacle')
        if layout not in OBSTACLE_FEATURES:
            raise InvalidSceneError(f'obstacle_features must be one of {OBSTACLE_FEATURES}, '
                                    f'got {shown(layout)}')
        scene = cls(name=scene_name(data.get('name', name or 'scene')),
                    start=vec('start', data['start'], 2), goal=vec('goal', data['goal'], 2),
                    obstacles=tuple(obstacles), duration=duration, dt=dt,
                    mass=positive_number(data.get('mass', 1.0), 'mass'),
                    rollout_box=vec('rollout_box',
                                    data.get('rollout_box', cls.rollout_box), 4),
                    obstacle_features=layout)
        xmin, xmax, ymin, ymax = scene.rollout_box
        if not (xmin < xmax and ymin < ymax):
            raise InvalidSceneError(f'rollout_box must be [xmin, xmax, ymin, ymax] with '
                                    f'xmin < xmax and ymin < ymax, got {list(scene.rollout_box)}')
        for label, p in (('start', scene.start), ('goal', scene.goal)):
            for i, ob in enumerate(scene.obstacles):
                if math.dist(p, ob.centre) <= ob.radius:
                    raise InvalidSceneError(f'{label} {p} lies inside obstacle {i}')
        ew = data.get('expert_weights')
        if ew is not None:
            scene = dataclasses.replace(scene, expert_weights=scene._expand_weights(ew))
        return scene

    def _expand_weights(self, ew) -> dict:
        """Expand weights by phase to weights by name.

        {'running': {'goal': .., 'obstacle': ..}, 'terminal': {..}} -> {'running/goal': ..}.

        'obstacle' sets every obstacle_i not given explicitly.
        """
        if not isinstance(ew, dict) or set(ew) - {'running', 'terminal'}:
            raise InvalidSceneError("expert_weights needs the keys 'running' and 'terminal'")
        out = {}
        for phase in ('running', 'terminal'):
            given = ew.get(phase) or {}
            if not isinstance(given, dict):
                raise InvalidSceneError(f'expert_weights {phase} must be a mapping, got '
                                        f'{shown(given)}')
            given = dict(given)
            shared = given.pop('obstacle', None)
            if self.obstacle_features == 'summed':
                given.setdefault('obstacle', shared)
            else:
                for i in range(len(self.obstacles)):
                    given.setdefault(f'obstacle_{i}', shared)
            for key, value in given.items():
                out[f'{phase}/{key}'] = value
        return expert_weights_by_name(out, self.feature_names())

    def to_dict(self) -> dict:
        """Return the YAML layout (inverse of from_dict)."""
        data = {'name': self.name, 'start': list(self.start), 'goal': list(self.goal),
                'duration': self.duration, 'dt': self.dt, 'mass': self.mass,
                'rollout_box': list(self.rollout_box),
                'obstacles': [{'centre': list(o.centre), 'radius': o.radius,
                               'margin': o.margin} for o in self.obstacles]}
        if self.obstacle_features != 'per_obstacle':
            data['obstacle_features'] = self.obstacle_features
        if self.expert_weights is not None:
            data['expert_weights'] = {
                phase: {k.split('/', 1)[1]: v for k, v in self.expert_weights.items()
                        if k.startswith(phase + '/')} for phase in ('running', 'terminal')}
        return data

    @classmethod
    def from_yaml(cls, path) -> 'PointMassScene':
        """Load a scene file.

        Raises InvalidSceneError, naming the file, if it is unreadable or malformed.
        """
        return load_scene_file(path, cls.from_dict)


def _weights(goal, xreg, ureg, obstacle, t_goal, t_xreg, t_obstacle) -> dict:
    return {'running': {'goal': goal, 'xreg': xreg, 'ureg': ureg, 'obstacle': obstacle},
            'terminal': {'goal': t_goal, 'xreg': t_xreg, 'obstacle': t_obstacle}}


_EXPERT = _weights(goal=0.05, xreg=0.01, ureg=0.02, obstacle=40.0,
                   t_goal=50.0, t_xreg=0.01, t_obstacle=40.0)

#: The built-in scenes (config/pm*.yaml hold the same, as examples of the --scene format).
SCENES = {
    # FINDINGS: a centre exactly on the start-goal line is symmetric (every solve goes
    # straight through); (5, 4.8) breaks the symmetry.
    'pm1': {'name': 'pm1', 'start': [0.0, 5.0], 'goal': [10.0, 5.0], 'duration': 1.5, 'dt': 0.05,
            'obstacles': [{'centre': [5.0, 4.8], 'radius': 1.0, 'margin': 0.5}],
            'expert_weights': _EXPERT},
    'pm2': {'name': 'pm2', 'start': [0.0, 5.0], 'goal': [10.0, 5.0], 'duration': 2.5, 'dt': 0.05,
            'obstacles': [{'centre': c, 'radius': 1.0, 'margin': 0.5} for c in
                          ([2.5, 4.4], [5.0, 6.6], [5.0, 3.1], [7.5, 5.4])],
            'expert_weights': _EXPERT},
    'pm3': {'name': 'pm3', 'start': [0.0, 5.0], 'goal': [10.0, 5.0], 'duration': 2.5, 'dt': 0.05,
            'obstacles': [{'centre': c, 'radius': 0.9, 'margin': 0.5} for c in
                          ([2.6, 5.3], [4.6, 7.3], [5.1, 3.6], [7.4, 5.9], [7.8, 2.6])],
            'expert_weights': _EXPERT},
}


def builtin_scene(name: str) -> PointMassScene:
    if name not in SCENES:
        raise InvalidSceneError(f'unknown point-mass scene {name!r}; known {list(SCENES)}')
    return PointMassScene.from_dict(SCENES[name])


def point_mass_model(mass: float) -> pin.Model:
    """Pinocchio model: prismatic x then prismatic y, the mass on the last body, no gravity."""
    model = pin.Model()
    jx = model.addJoint(0, pin.JointModelPX(), pin.SE3.Identity(), 'px')
    model.appendBodyToJoint(jx, pin.Inertia.Zero(), pin.SE3.Identity())
    jy = model.addJoint(jx, pin.JointModelPY(), pin.SE3.Identity(), 'py')
    model.appendBodyToJoint(jy, pin.Inertia(mass, np.zeros(3), np.eye(3) * 1e-3),
                            pin.SE3.Identity())
    model.addFrame(pin.Frame('point', jy, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    model.gravity.linear[:] = 0.0
    return model


class PointMassTask(Task):
    """A point-mass scene as a Task.

    Args:
        scene: the scene; its expert_weights may be None for a learner-only task.
        name: registry name (default the scene's).
    """

    demo_tol = DEMO_TOL
    demo_max_iter = DEMO_MAX_ITER

    goal_tolerance = 0.5

    def __init__(self, scene: PointMassScene, *, name: str | None = None):
        self.scene = scene
        self.name = name or scene.name
        self.model = point_mass_model(scene.mass)
        self.x_start = np.array([*scene.start, 0.0, 0.0])
        self.feature_names = scene.feature_names()
        self.expert_weights = (None if scene.expert_weights is None else
                               np.array([scene.expert_weights[n] for n in self.feature_names]))
        self._demo: Trajectory | None = None

    def make_ocp(self, *, x0=None, horizon: int | None = None) -> FeatureOCP:
        sc = self.scene
        state = crocoddyl.StateMultibody(self.model)
        actuation = crocoddyl.ActuationModelFull(state)
        nu = actuation.nu
        frame = self.model.getFrameId('point')
        goal = np.array([*sc.goal, 0.0, 0.0])

        def features(terminal: bool):
            feats = [Feature('goal', crocoddyl.CostModelResidual(
                state, crocoddyl.ResidualModelState(state, goal, nu))),
                Feature('xreg', crocoddyl.CostModelResidual(
                    state, crocoddyl.ResidualModelState(state, self.x_start, nu)))]
            if not terminal:
                feats.append(Feature('ureg', crocoddyl.CostModelResidual(
                    state, crocoddyl.ResidualModelControl(state, nu))))
            discs = []
            for ob in sc.obstacles:
                residual = crocoddyl.ResidualModelFrameTranslation(
                    state, frame, np.array([*ob.centre, 0.0]), nu)
                # Gauss-Newton Hessian (true_hessian=False): the true one is indefinite
                # inside the barrier and led SQP to a worse local minimum on PM3.
                activation = crocoddyl.ActivationModel2NormBarrier(
                    3, ob.radius + ob.margin, False)
                discs.append(crocoddyl.CostModelResidual(state, activation, residual))
            # unit: one knot on an obstacle's surface, 0.5 l^2.
            if sc.obstacle_features == 'summed':
                margin = max((ob.margin for ob in sc.obstacles), default=0.5)
                feats.append(Feature('obstacle', tuple(discs), unit=0.5 * margin ** 2))
            else:
                feats += [Feature(f'obstacle_{i}', cost, unit=0.5 * ob.margin ** 2)
                          for i, (ob, cost) in enumerate(zip(sc.obstacles, discs))]
            return feats

        def make_differential(costs):
            return crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs)

        return FeatureOCP(state=state, nu=nu,
                          x0=self.x_start if x0 is None else x0,
                          horizon=sc.horizon if horizon is None else int(horizon),
                          dt=sc.dt, running=features(False), terminal=features(True),
                          make_differential=make_differential)

    def goal_distance(self, traj: Trajectory) -> float:
        return float(np.linalg.norm(traj.xs[-1, :2] - np.asarray(self.scene.goal)))

    def obstacle_clearance(self, traj: Trajectory) -> np.ndarray:
        """(T+1, n_obstacles) distance of each knot to each obstacle's surface (m)."""
        p = traj.xs[:, None, :2]
        centres = np.array([o.centre for o in self.scene.obstacles]).reshape(1, -1, 2)
        radii = np.array([o.radius for o in self.scene.obstacles]).reshape(1, -1)
        return np.linalg.norm(p - centres, axis=2) - radii

    def collisions(self, traj: Trajectory) -> int:
        if not self.scene.obstacles:
            return 0
        return int((self.obstacle_clearance(traj) < 0).any(axis=1).sum())

    def rollout_starts(self, rng: np.random.Generator, n: int) -> list[np.ndarray]:
        """Return n starts drawn uniformly in rollout_box.

        They are outside every obstacle's margin and at least 0.5 m from the demonstration's
        start.
        """
        xmin, xmax, ymin, ymax = self.scene.rollout_box
        starts: list[np.ndarray] = []
        for _ in range(1000 * max(n, 1)):
            if len(starts) == n:
                break
            p = rng.uniform([xmin, ymin], [xmax, ymax])
            if np.linalg.norm(p - self.x_start[:2]) < 0.5:
                continue
            if any(np.linalg.norm(p - o.centre) < o.radius + o.margin
                   for o in self.scene.obstacles):
                continue
            starts.append(np.array([p[0], p[1], 0.0, 0.0]))
        if len(starts) < n:
            raise InvalidSceneError(f'could not draw {n} free starts in {self.scene.rollout_box}')
        return starts


def make_task(name: str, *, scene: PointMassScene | str | None = None) -> PointMassTask:
    """Registry hook: 'pm1' | 'pm2' | 'pm3', optionally with a scene (object or YAML path)."""
    if scene is None:
        scene = builtin_scene(name)
    elif not isinstance(scene, PointMassScene):
        scene = PointMassScene.from_yaml(scene)
    return PointMassTask(scene, name=name)
