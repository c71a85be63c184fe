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

from collections.abc import Mapping
import os

from moirl_ros.conversions import SceneSpec
from moirl_ros.core.errors import InvalidSceneError
from moirl_ros.robots import load_robot
from moirl_ros.robots.geometry import (box_from_dict, finite_vector, load_scene_file, one_of,
                                       scene_name, shown)

_TOP_KEYS = {'name', 'robot', 'robot_name', 'frame_id', 'goal', 'start', 'q0',
             'start_configuration', 'boxes', 'obstacles'}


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
    robot_name = one_of(data, ('robot', 'robot_name'), 'scene') or 'iiwa14'
    try:
        robot = load_robot(scene_name(robot_name, 'robot'))
    except KeyError as exc:  # UnknownRobotError
        raise InvalidSceneError(str(exc)) from exc
    start = one_of(data, ('start', 'q0', 'start_configuration'), 'scene')
    q0 = robot.q_home.copy() if start is None else finite_vector(
        start, robot.nq, f'start configuration ({", ".join(robot.joint_names)})')
    goal = data.get('goal')
    boxes_data = one_of(data, ('boxes', 'obstacles'), 'scene') or []
    if not isinstance(boxes_data, (list, tuple)):
        raise InvalidSceneError(f'boxes must be a list, got {shown(boxes_data)}')
    boxes = tuple(box_from_dict(i, b) for i, b in enumerate(boxes_data))
    names = [b.name for b in boxes]
    if len(set(names)) != len(names):
        raise InvalidSceneError(f'duplicate box names in {names}')
    scene = SceneSpec(name=scene_name(data.get('name', name)), robot_name=robot.name,
                      boxes=boxes,
                      goal=None if goal is None else finite_vector(goal, 3, 'goal'),
                      joint_names=robot.joint_names, start=q0,
                      frame_id=scene_name(data.get('frame_id', 'world'), 'frame_id'))
    return scene, sorted(str(k) for k in set(data) - _TOP_KEYS)   # YAML keys: any type


def load_scene(path: str | os.PathLike) -> tuple[SceneSpec, list[str]]:
    """Load a scene file (see the module docstring for the layout).

    Args:
        path: YAML file.

    Returns:
        The scene and the sorted list of ignored top-level keys.

    Raises:
        InvalidSceneError: the file is unreadable, not YAML, or malformed (named).
    """
    return load_scene_file(path, scene_from_dict)


def default_scene(robot_name: str = 'iiwa14') -> SceneSpec:
    """Return the robot alone at its home configuration: no boxes, no goal."""
    robot = load_robot(robot_name)
    return SceneSpec(name='empty', robot_name=robot.name, joint_names=robot.joint_names,
                     start=robot.q_home.copy())
