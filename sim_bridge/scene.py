"""Scene files of the simulator: a YAML mapping with a goal, boxes and a start configuration.

The layout (unknown top-level keys, e.g. a task's expert weights or horizon, are ignored and
reported, so one task file serves the simulator and the task)::

    name: kuka                      # optional, default: the file name
    robot: iiwa14                   # optional, default iiwa14 (alias robot_name)
    frame_id: world                 # optional
    goal: [0.55, 0.2, 0.45]         # end-effector goal, m (optional)
    start: [0.0, 0.6, 0.0, -1.2, 0.0, 0.9, 0.0]   # rad, robot joint order (alias q0,
                                    # start_configuration); default the robot's home
    boxes:                          # alias obstacles
      - name: wall                  # optional, default box_<i>
        position: [0.5, -0.3, 0.3]  # centre, m (alias centre, center, pos)
        size: [0.2, 0.2, 0.6]       # full edge lengths, m, like shape_msgs BOX
                                    # (or half_extents: [0.1, 0.1, 0.3])
        quaternion: [1, 0, 0, 0]    # optional, w x y z (or rpy: [r, p, y] in rad)

A box may also be written ``pose: {position: [...], quaternion: [...]}``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping

import numpy as np

from moirl_ros.conversions import SceneSpec
from moirl_ros.core.errors import InvalidSceneError
from moirl_ros.robots import Box, load_robot

_TOP_KEYS = {'name', 'robot', 'robot_name', 'frame_id', 'goal', 'start', 'q0',
             'start_configuration', 'boxes', 'obstacles'}


def _vector(value, n: int, what: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InvalidSceneError(f'{what} is not numeric: {value!r}') from exc
    if arr.shape != (n,) or not np.isfinite(arr).all():
        raise InvalidSceneError(f'{what} must be {n} finite numbers, got {value!r}')
    return arr


def _first(data: Mapping, keys: tuple[str, ...], what: str):
    found = [k for k in keys if k in data]
    if len(found) > 1:
        raise InvalidSceneError(f'{what}: give only one of {", ".join(found)}')
    return data[found[0]] if found else None


def _rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    """R = Rz(y) Ry(p) Rx(r), the URDF convention."""
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p),
                              math.cos(y), math.sin(y))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _box(i: int, data) -> Box:
    what = f'box {i}'
    if not isinstance(data, Mapping):
        raise InvalidSceneError(f'{what} must be a mapping, got {data!r}')
    name = str(data.get('name', f'box_{i}'))
    what = f'box {i} ({name!r})'
    pose = data.get('pose', {})
    if not isinstance(pose, Mapping):
        raise InvalidSceneError(f'{what}: pose must be a mapping, got {pose!r}')
    merged = {**pose, **{k: v for k, v in data.items() if k != 'pose'}}
    known = {'name', 'position', 'centre', 'center', 'pos', 'size', 'half_extents',
             'quaternion', 'rpy', 'orientation'}
    unknown = sorted(set(merged) - known)
    if unknown:
        raise InvalidSceneError(f'{what}: unknown keys {unknown}; known {sorted(known)}')
    position = _first(merged, ('position', 'centre', 'center', 'pos'), what)
    if position is None:
        raise InvalidSceneError(f'{what} has no position')
    size = _first(merged, ('size', 'half_extents'), what)
    if size is None:
        raise InvalidSceneError(f'{what} has no size (full edge lengths) or half_extents')
    half = _vector(size, 3, f'{what} size')
    if 'size' in merged:
        half = 0.5 * half
    quat = _first(merged, ('quaternion', 'orientation'), what)
    rpy = merged.get('rpy')
    if quat is not None and rpy is not None:
        raise InvalidSceneError(f'{what}: give a quaternion or rpy, not both')
    rotation = np.eye(3)
    if quat is not None:
        w, x, y, z = _vector(quat, 4, f'{what} quaternion (w x y z)')
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if norm < 1e-9:
            raise InvalidSceneError(f'{what}: quaternion is zero')
        w, x, y, z = w / norm, x / norm, y / norm, z / norm
        rotation = np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    elif rpy is not None:
        rotation = _rpy_matrix(*_vector(rpy, 3, f'{what} rpy'))
    return Box(name, _vector(position, 3, f'{what} position'), half, rotation)


def scene_from_dict(data, *, name: str = 'scene') -> tuple[SceneSpec, list[str]]:
    """Build and validate a scene from the YAML layout of this module.

    Args:
        data: the parsed YAML mapping.
        name: scene name when the mapping has none.

    Returns:
        The scene and the sorted list of ignored top-level keys.

    Raises:
        InvalidSceneError: naming the offending field (unknown robot included).
    """
    if not isinstance(data, Mapping):
        raise InvalidSceneError(f'a scene must be a mapping, got {type(data).__name__}')
    robot_name = _first(data, ('robot', 'robot_name'), 'scene') or 'iiwa14'
    try:
        robot = load_robot(str(robot_name))
    except KeyError as exc:  # UnknownRobotError
        raise InvalidSceneError(str(exc)) from exc
    start = _first(data, ('start', 'q0', 'start_configuration'), 'scene')
    q0 = robot.q_home.copy() if start is None else _vector(
        start, robot.nq, f'start configuration ({", ".join(robot.joint_names)})')
    goal = data.get('goal')
    boxes_data = _first(data, ('boxes', 'obstacles'), 'scene') or []
    if not isinstance(boxes_data, (list, tuple)):
        raise InvalidSceneError(f'boxes must be a list, got {boxes_data!r}')
    boxes = tuple(_box(i, b) for i, b in enumerate(boxes_data))
    names = [b.name for b in boxes]
    if len(set(names)) != len(names):
        raise InvalidSceneError(f'duplicate box names in {names}')
    scene = SceneSpec(name=str(data.get('name', name)), robot_name=robot.name, boxes=boxes,
                      goal=None if goal is None else _vector(goal, 3, 'goal'),
                      joint_names=robot.joint_names, start=q0,
                      frame_id=str(data.get('frame_id', 'world')))
    return scene, sorted(set(data) - _TOP_KEYS)


def load_scene(path: str | os.PathLike) -> tuple[SceneSpec, list[str]]:
    """Load a scene file (see the module docstring for the layout).

    Args:
        path: YAML file.

    Returns:
        The scene and the sorted list of ignored top-level keys.

    Raises:
        InvalidSceneError: the file is unreadable, not YAML, or malformed (named).
    """
    import yaml

    try:
        with open(path, encoding='utf-8') as fh:
            data = yaml.safe_load(fh)
    except (OSError, yaml.YAMLError) as exc:
        raise InvalidSceneError(f'cannot read scene file {os.fspath(path)}: {exc}') from exc
    stem = os.path.splitext(os.path.basename(os.fspath(path)))[0]
    try:
        return scene_from_dict(data, name=stem)
    except InvalidSceneError as exc:
        raise InvalidSceneError(f'{os.fspath(path)}: {exc}') from exc


def default_scene(robot_name: str = 'iiwa14') -> SceneSpec:
    """The robot alone at its home configuration: no boxes, no goal."""
    robot = load_robot(robot_name)
    return SceneSpec(name='empty', robot_name=robot.name, joint_names=robot.joint_names,
                     start=robot.q_home.copy())
