"""Seeded random scenes for held-out evaluation: the point mass and the Kuka reach.

Every scene is drawn from a numpy Generator, so one seed gives the same scenes. Its features
are the scene-independent ones (the point mass's discs summed into one 'obstacle' feature,
the Kuka's one obstacle feature per wrist link), so weights learned in one scene apply in
any other. A scene is kept only if its expert (the given weights) does the task in it
(Task.success of its demonstration); a scene whose expert fails is drawn again and counted,
and so is one whose geometry is impossible (start or goal inside an obstacle, a box in the
robot's base).

- Point mass: discs between start and goal, the first one across the straight line.
- Kuka: boxes where they matter: each placed over a point of a wrist link on the expert's
  path without boxes (so that path collides and the expert must go round), a reachable goal
  (the expert reaches it without boxes), a collision-free start clear of the margins.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

from moirl_ros.core import residuals
from moirl_ros.core.errors import InvalidOptionsError, InvalidSceneError, MoirlError
from moirl_ros.core.tasks import kuka, pointmass
from moirl_ros.robots import Box, load_robot
import numpy as np
import pinocchio as pin

#: Tasks the generator draws scenes of.
SCENE_TASKS = ('pm', 'kuka')

#: Point mass: start (0, y0) and goal (10, y1), y0, y1 in this range (m).
PM_Y_RANGE = (3.5, 6.5)
#: Point mass: number of discs (inclusive), radius range (m), activation margin (m).
PM_DISCS = (1, 5)
PM_RADIUS = (0.6, 1.1)
PM_MARGIN = 0.5
#: Point mass: the discs' centres lie this far (along the line, share) between start and goal.
PM_ALONG = (0.15, 0.85)
#: Point mass: the first disc's centre is at most this share of its radius off the line
#: (across it: the straight path collides), at least PM_MIN_OFFSET m (a centre on the line is
#: symmetric, every solve goes straight through).
PM_FIRST_OFFSET = 0.5
PM_MIN_OFFSET = 0.1
#: Point mass: the other discs' centres are within this distance of the line (m).
PM_SPREAD = 2.5
#: Point mass: start and goal keep this clearance (m) from every disc's margin.
PM_CLEARANCE = 0.3
PM_DURATION = 2.5

#: Kuka: each joint of the start is the built-in start's plus U(-x, x) (rad).
KUKA_START_NOISE = 0.2
#: Kuka: the goal is drawn uniformly in this box (m): in front, on the other side of the
#: start's end effector (0.45, -0.35, 0.45).
KUKA_GOAL_BOX = ((0.35, 0.65), (0.1, 0.45), (0.3, 0.65))
#: Kuka: number of boxes (inclusive) and each box's full edge lengths (m).
KUKA_BOXES = (1, 4)
KUKA_BOX_SIZE = (0.06, 0.25)
#: Kuka: boxes are placed over the free path's knots in this share of the motion (not at
#: the start, not at the goal).
KUKA_PATH_SHARE = (0.2, 0.8)
#: Kuka: a box keeps this clearance (m) from the goal and the start's capsules keep the
#: activation margin plus this from every box.
KUKA_GOAL_CLEARANCE = 0.15
KUKA_START_CLEARANCE = 0.02
#: Kuka: placements tried per box before the scene is impossible.
KUKA_BOX_TRIES = 20


@dataclasses.dataclass(frozen=True)
class DrawnScenes:
    """Scenes drawn by :func:`random_tasks`.

    Attributes:
        tasks: the scenes as tasks with the expert's weights (their demonstrations solved).
        draws: scenes drawn in all.
        expert_failed: drawn scenes whose expert did not do the task (redrawn).
        impossible: drawn scenes with an impossible geometry (redrawn).
    """

    tasks: tuple
    draws: int
    expert_failed: int
    impossible: int


def nominal_expert(task: str) -> dict[str, float]:
    """Return the built-in expert weights of a task ('pm' or 'kuka') by scene-free name."""
    check_scene_task(task)
    if task == 'pm':
        scene = pointmass.PointMassScene.from_dict(
            dict(pointmass.SCENES['pm1'], obstacle_features='summed'))
    else:
        scene = kuka.builtin_scene('kuka')
    return dict(scene.expert_weights)


def perturbed_expert(weights: dict[str, float], rng: np.random.Generator, *,
                     sigma: float = 0.5) -> dict[str, float]:
    """Each weight times a log-normal factor exp(N(0, sigma^2)), drawn in name order.

    Raises:
        InvalidOptionsError: sigma < 0 or not finite.
    """
    if not (math.isfinite(sigma) and sigma >= 0):
        raise InvalidOptionsError(f'sigma must be a finite number >= 0, got {sigma!r}')
    return {k: float(v * np.exp(sigma * rng.standard_normal())) for k, v in weights.items()}


def check_scene_task(task: str) -> None:
    """Raise InvalidOptionsError unless task is one of SCENE_TASKS."""
    if task not in SCENE_TASKS:
        raise InvalidOptionsError(f'unknown scene task {task!r}; known {list(SCENE_TASKS)}')


def random_tasks(task: str, rng: np.random.Generator, n: int, *,
                 expert_weights: dict[str, float] | None = None, max_draws: int | None = None,
                 name: str = 'random', **limits) -> DrawnScenes:
    """Draw n random scenes whose expert does the task.

    Args:
        task: 'pm' or 'kuka'.
        rng: the only source of randomness: one seed, one list of scenes.
        n: scenes wanted, >= 0.
        expert_weights: by name (:func:`nominal_expert`'s names); default the nominal expert.
        max_draws: most scenes drawn before giving up; default 20 n + 20.
        name: prefix of the scene names (``<name>_<i>``).
        **limits: overrides of the draw's ranges: pm ``discs`` (lo, hi), ``radius`` (lo,
            hi); kuka ``boxes`` (lo, hi), ``box_size`` (lo, hi).

    Returns:
        The scenes and the draw counts.

    Raises:
        InvalidOptionsError: unknown task or limit, n < 0, an expert without a feature's
            weight.
        InvalidSceneError: fewer than n scenes after max_draws draws (impossible scenes:
            the counts of failed experts and impossible geometries are in the message).
    """
    check_scene_task(task)
    if n < 0:
        raise InvalidOptionsError(f'n must be >= 0, got {n}')
    draw: Callable = _draw_pm if task == 'pm' else _draw_kuka
    known = {'pm': {'discs', 'radius'}, 'kuka': {'boxes', 'box_size'}}[task]
    unknown = sorted(set(limits) - known)
    if unknown:
        raise InvalidOptionsError(f'{task} scenes take no limit {unknown}; known {sorted(known)}')
    weights = dict(nominal_expert(task) if expert_weights is None else expert_weights)
    missing = sorted(set(nominal_expert(task)) - set(weights))
    if missing:
        raise InvalidOptionsError(f'expert weights miss {missing}')
    max_draws = 20 * n + 20 if max_draws is None else int(max_draws)
    tasks, draws, failed, impossible = [], 0, 0, 0
    while len(tasks) < n:
        if draws >= max_draws:
            raise InvalidSceneError(
                f'drew {len(tasks)} of {n} {task} scenes in {draws} draws: the expert failed '
                f'in {failed}, {impossible} were impossible (start, goal or robot base in an '
                'obstacle); the limits leave no possible scene')
        draws += 1
        try:
            candidate = draw(rng, f'{name}_{len(tasks)}', weights, **limits)
        except InvalidSceneError:
            impossible += 1
            continue
        if candidate is None:
            failed += 1
            continue
        tasks.append(candidate)
    return DrawnScenes(tasks=tuple(tasks), draws=draws, expert_failed=failed,
                       impossible=impossible)


# ---------------------------------------------------------------------------- point mass
def _draw_pm(rng, name, weights, *, discs=PM_DISCS, radius=PM_RADIUS):
    """One point-mass task whose expert succeeds, or None (expert failed).

    Raises InvalidSceneError for an impossible geometry.
    """
    start = np.array([0.0, rng.uniform(*PM_Y_RANGE)])
    goal = np.array([10.0, rng.uniform(*PM_Y_RANGE)])
    line = goal - start
    length = float(np.linalg.norm(line))
    normal = np.array([-line[1], line[0]]) / length
    obstacles = []
    for i in range(int(rng.integers(discs[0], discs[1] + 1))):
        r = float(rng.uniform(*radius))
        along = start + rng.uniform(*PM_ALONG) * line
        if i == 0:
            off = rng.uniform(PM_MIN_OFFSET, max(PM_FIRST_OFFSET * r, PM_MIN_OFFSET))
            off *= rng.choice([-1.0, 1.0])
        else:
            off = rng.uniform(-PM_SPREAD, PM_SPREAD)
        centre = along + off * normal
        for label, p in (('start', start), ('goal', goal)):
            if np.linalg.norm(p - centre) < r + PM_MARGIN + PM_CLEARANCE:
                raise InvalidSceneError(f'{label} within the margin of disc {i}')
        obstacles.append(pointmass.Obstacle(centre=(float(centre[0]), float(centre[1])),
                                            radius=r, margin=PM_MARGIN))
    scene = pointmass.PointMassScene(
        name=name, start=(0.0, float(start[1])), goal=(10.0, float(goal[1])),
        obstacles=tuple(obstacles), duration=PM_DURATION, obstacle_features='summed',
        rollout_box=(-1.0, 2.0, float(start[1]) - 4.0, float(start[1]) + 4.0),
        expert_weights={n: weights[n] for n in _pm_names()})
    task = pointmass.PointMassTask(scene, name=name)
    try:
        ok = task.success(task.demonstration())
    except MoirlError:
        ok = False
    return task if ok else None


def _pm_names() -> tuple[str, ...]:
    return pointmass.PointMassScene(name='x', start=(0, 0), goal=(1, 0), obstacles=(),
                                    duration=1.0, obstacle_features='summed').feature_names()


# ---------------------------------------------------------------------------- Kuka
def _draw_kuka(rng, name, weights, *, boxes=KUKA_BOXES, box_size=KUKA_BOX_SIZE):
    """One Kuka task whose expert succeeds among boxes that block its free path, or None.

    Raises InvalidSceneError for an impossible geometry (a goal out of reach included).
    """
    robot = load_robot('iiwa14')
    model = robot.model
    start = np.clip(np.asarray(kuka.SCENES['kuka']['start'], dtype=float)
                    + rng.uniform(-KUKA_START_NOISE, KUKA_START_NOISE, robot.nq),
                    model.lowerPositionLimit + kuka.JOINT_LIMIT_MARGIN,
                    model.upperPositionLimit - kuka.JOINT_LIMIT_MARGIN)
    goal = np.array([rng.uniform(*axis) for axis in KUKA_GOAL_BOX])
    n_boxes = int(rng.integers(boxes[0], boxes[1] + 1))
    flat = {n: weights[n] for n in kuka.feature_names(robot, (), 'per_link')}

    def task_of(boxes_):
        scene = kuka.KukaScene(name=name, start=start, goal=goal, boxes=tuple(boxes_),
                               expert_weights=flat)
        return kuka.KukaTask(scene, name=name)
    free = task_of(())           # check_scene: reach, floor, limits, start
    try:
        free_demo = free.demonstration()
    except MoirlError:
        return None
    if not free.success(free_demo):
        return None              # the goal is not reachable for this expert
    data = model.createData()
    pin.forwardKinematics(model, data, start)
    start_segments = [(c, c.segment(data.oMi[c.parent_joint])) for c in robot.capsules]
    capsules = robot.capsules[-kuka.N_FEATURE_CAPSULES:]
    placed = []
    for j in range(n_boxes):
        for _ in range(KUKA_BOX_TRIES):
            # Geometry only (no solve) between draws: the rng stream is the solver's none.
            share, t = rng.uniform(*KUKA_PATH_SHARE), rng.uniform(0.0, 1.0)
            cap = capsules[int(rng.integers(len(capsules)))]
            half = 0.5 * rng.uniform(*box_size, 3)
            offset = rng.uniform(-0.8, 0.8, 3)
            k = int(round(share * free_demo.horizon))
            pin.forwardKinematics(model, data, free_demo.xs[k, :robot.nq])
            a, b = cap.segment(data.oMi[cap.parent_joint])
            # The link's point is inside the box: the free path collides with it.
            box = Box(name=f'box_{j}', position=a + t * (b - a) + offset * half,
                      half_extents=half)
            if _point_box_distance(goal, box) < KUKA_GOAL_CLEARANCE:
                continue
            if min(_segment_box_distance(sa, sb, box) - c.radius
                   for c, (sa, sb) in start_segments) < free.scene.margin + KUKA_START_CLEARANCE:
                continue
            placed.append(box)
            break
        else:
            raise InvalidSceneError(f'no place for box {j} clear of the start and the goal')
    task = task_of(placed)       # check_scene: boxes in the base, start in collision
    if task.collisions(free_demo) == 0:
        raise InvalidSceneError('the boxes do not block the free path')
    try:
        ok = task.success(task.demonstration())
    except MoirlError:
        ok = False
    return task if ok else None


def _point_box_distance(p: np.ndarray, box: Box) -> float:
    """Distance (m) from a point to a box, 0 inside."""
    local = box.rotation.T @ (p - box.position)
    return float(np.linalg.norm(np.maximum(np.abs(local) - box.half_extents, 0.0)))


def _segment_box_distance(a: np.ndarray, b: np.ndarray, box: Box) -> float:
    """Signed distance (m) from the segment a-b to a box (residuals' exact one)."""
    dist = (residuals._native.segment_box_distance if residuals.native_available()
            else residuals.segment_box_distance)
    R, c = box.rotation, box.position
    return float(dist(R.T @ (a - c), R.T @ (b - c), box.half_extents)[0])
