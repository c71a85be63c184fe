"""Collision primitives (robot capsules, obstacle boxes) and the MJCF scene writer."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
import math
import os
import reprlib
import xml.etree.ElementTree as ET

from moirl_ros.core.errors import InvalidSceneError
import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class Capsule:
    """A capsule rigidly attached to a Pinocchio joint.

    The capsule is the set of points within ``radius`` of the segment of length ``length``
    centred on the origin of ``placement`` along its local z axis.

    Attributes:
        name: unique name, e.g. ``'iiwa_link_7_capsule'``.
        link: name of the link (body) it covers.
        parent_joint: Pinocchio joint index the capsule moves with (0 = universe).
        parent_frame: Pinocchio frame index of the link's body frame.
        placement: capsule frame relative to the parent joint frame.
        radius: m.
        length: segment length (m); the capsule's total length is ``length + 2 radius``.
    """

    name: str
    link: str
    parent_joint: int
    parent_frame: int
    placement: pin.SE3
    radius: float
    length: float

    def segment(self, oMi: pin.SE3) -> tuple[np.ndarray, np.ndarray]:
        """End points of the segment in the world, given the parent joint placement.

        Args:
            oMi: world placement of ``parent_joint`` (``data.oMi[parent_joint]``).

        Returns:
            Two (3,) points.
        """
        oMc = oMi * self.placement
        half = 0.5 * self.length * oMc.rotation[:, 2]
        return oMc.translation - half, oMc.translation + half


@dataclass(frozen=True)
class Box:
    """A fixed box obstacle.

    Attributes:
        name: unique name within a scene.
        position: (3,) centre in the world (m).
        half_extents: (3,) half edge lengths along the box axes (m), all > 0.
        rotation: (3, 3) box axes in the world (columns), a rotation matrix.
    """

    name: str
    position: np.ndarray
    half_extents: np.ndarray
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        # Frozen dataclass: normalise the arrays through object.__setattr__.
        pos = np.asarray(self.position, dtype=float).reshape(-1)
        half = np.asarray(self.half_extents, dtype=float).reshape(-1)
        rot = np.asarray(self.rotation, dtype=float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise InvalidSceneError(f'box {self.name!r}: position must be 3 finite numbers, '
                                    f'got {self.position!r}')
        if half.shape != (3,) or not np.all(np.isfinite(half)) or np.any(half <= 0.0):
            raise InvalidSceneError(f'box {self.name!r}: half_extents must be 3 positive '
                                    f'numbers, got {half.tolist()}')
        if rot.shape != (3, 3) or not np.allclose(rot.T @ rot, np.eye(3), atol=1e-6) \
                or np.linalg.det(rot) < 0.0:
            raise InvalidSceneError(f'box {self.name!r}: rotation must be a 3x3 rotation '
                                    'matrix')
        object.__setattr__(self, 'position', pos)
        object.__setattr__(self, 'half_extents', half)
        object.__setattr__(self, 'rotation', rot)

    @property
    def placement(self) -> pin.SE3:
        """World placement of the box frame."""
        return pin.SE3(self.rotation, self.position)

    @property
    def quaternion_wxyz(self) -> np.ndarray:
        """(4,) orientation as MuJoCo writes it (w, x, y, z)."""
        q = pin.Quaternion(self.rotation).coeffs()  # x, y, z, w
        return np.array([q[3], q[0], q[1], q[2]])


def _fmt(values) -> str:
    return ' '.join(repr(float(v)) for v in np.asarray(values).reshape(-1))


def add_scene(mjcf: str, *, boxes=(), goal=None, goal_radius: float = 0.02) -> str:
    """Add obstacle boxes and a goal site to an MJCF document.

    Boxes collide with robot geoms that have ``contype`` 1 (see
    :func:`moirl_ros.robots.iiwa14.mjcf`); the goal is a visual-only site.

    Args:
        mjcf: an MJCF document with a ``<worldbody>``.
        boxes: iterable of :class:`Box`; geoms are named ``obstacle_<box.name>``.
        goal: (3,) goal position of the end effector, or None; the site is named ``goal``.
        goal_radius: radius of the goal marker (m).

    Returns:
        The new MJCF document.

    Raises:
        InvalidSceneError: duplicate box names, or a document without ``<worldbody>``.
    """
    root = ET.fromstring(mjcf)
    world = root.find('worldbody')
    if world is None:
        raise InvalidSceneError('MJCF has no <worldbody> to add a scene to')
    seen = set()
    for box in boxes:
        if box.name in seen:
            raise InvalidSceneError(f'duplicate obstacle name {box.name!r}')
        seen.add(box.name)
        ET.SubElement(world, 'geom', {
            'name': f'obstacle_{box.name}', 'type': 'box',
            'pos': _fmt(box.position), 'quat': _fmt(box.quaternion_wxyz),
            'size': _fmt(box.half_extents), 'contype': '0', 'conaffinity': '1',
            'rgba': '0.3 0.3 0.8 0.6'})
    if goal is not None:
        g = np.asarray(goal, dtype=float).reshape(-1)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise InvalidSceneError(f'goal must be 3 finite numbers, got {goal!r}')
        ET.SubElement(world, 'site', {'name': 'goal', 'pos': _fmt(g),
                                      'size': repr(float(goal_radius)),
                                      'rgba': '0 0.8 0 0.5'})
    return ET.tostring(root, encoding='unicode')


@dataclass(frozen=True)
class Scene:
    """What :meth:`moirl_ros.robots.RobotModel.mjcf` adds around the robot.

    Attributes:
        boxes: obstacle boxes.
        goal: (3,) end-effector goal position (m), or None.
    """

    boxes: tuple[Box, ...] = ()
    goal: np.ndarray | None = None


# ---------------------------------------------------------------------------- scene files
_SHOWN = reprlib.Repr()     # (Python 3.11's takes no arguments)
_SHOWN.maxlevel, _SHOWN.maxlist, _SHOWN.maxtuple, _SHOWN.maxdict = 3, 20, 20, 10
_SHOWN.maxstring = _SHOWN.maxother = _SHOWN.maxlong = 200


def shown(value) -> str:
    """Return the repr of a scene-file value for an error message, cut short.

    YAML anchors can make a file of a few hundred bytes a value of 9 ** 9 numbers (they
    share their lists): a full repr would never end.
    """
    return _SHOWN.repr(value)


def finite_vector(value, n: int, what: str) -> np.ndarray:
    """(n,) floats from a scene-file value, or InvalidSceneError naming ``what``."""
    if isinstance(value, bool) or (isinstance(value, (list, tuple))
                                   and any(isinstance(v, bool) for v in value)):
        raise InvalidSceneError(f'{what} is not numeric: {shown(value)}')
    if isinstance(value, (list, tuple)) and (
            len(value) != n or any(isinstance(v, (list, tuple, Mapping)) for v in value)):
        # Before numpy reads it: nested lists (YAML anchors) may hold billions of numbers.
        raise InvalidSceneError(f'{what} must be {n} finite numbers, got {shown(value)}')
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InvalidSceneError(f'{what} is not numeric: {shown(value)}') from exc
    if arr.shape != (n,) or not np.isfinite(arr).all():
        raise InvalidSceneError(f'{what} must be {n} finite numbers, got {shown(value)}')
    return arr


def scene_name(value, what: str = 'name') -> str:
    """Return a scene or box name from a scene-file value (a string or a number).

    Else InvalidSceneError naming ``what``.
    """
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        raise InvalidSceneError(f'{what} must be a string, got {shown(value)}')
    return str(value)


def positive_number(value, what: str) -> float:
    """Return a positive finite float from a scene-file value.

    Else InvalidSceneError naming ``what``.
    """
    if isinstance(value, bool):     # YAML's true would read as 1.0
        raise InvalidSceneError(f'{what} is not a number: {value!r}')
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidSceneError(f'{what} is not a number: {shown(value)}') from exc
    if not (math.isfinite(v) and v > 0):
        raise InvalidSceneError(f'{what} must be positive and finite, got {shown(value)}')
    return v


def one_of(data: Mapping, keys: tuple[str, ...], what: str):
    """Return the value of whichever of ``keys`` is in ``data``.

    None if none; an error if several.
    """
    found = [k for k in keys if k in data]
    if len(found) > 1:
        raise InvalidSceneError(f'{what}: give only one of {", ".join(found)}')
    return data[found[0]] if found else None


#: Keys of a box in a scene file (config/kuka.yaml documents the layout).
BOX_KEYS = frozenset({'name', 'position', 'centre', 'center', 'pos', 'size', 'half_extents',
                      'quaternion', 'orientation', 'rpy'})


def box_from_dict(i: int, data) -> Box:
    """Box ``i`` of a scene file.

    Position, size (full edges) or half_extents, and an optional quaternion [w, x, y, z] or
    rpy (URDF convention), directly or under ``pose``.
    """
    what = f'box {i}'
    if not isinstance(data, Mapping):
        raise InvalidSceneError(f'{what} must be a mapping, got {shown(data)}')
    name = scene_name(data.get('name', f'box_{i}'), f'box {i} name')
    what = f'box {i} ({name!r})'
    pose = data.get('pose', {}) or {}
    if not isinstance(pose, Mapping):
        raise InvalidSceneError(f'{what}: pose must be a mapping, got {shown(pose)}')
    merged = {**pose, **{k: v for k, v in data.items() if k != 'pose'}}
    unknown = sorted(set(merged) - BOX_KEYS, key=str)     # YAML keys: not only strings
    if unknown:
        raise InvalidSceneError(f'{what}: unknown keys {unknown}; known {sorted(BOX_KEYS)}')
    position = one_of(merged, ('position', 'centre', 'center', 'pos'), what)
    if position is None:
        raise InvalidSceneError(f'{what} has no position')
    size = one_of(merged, ('size', 'half_extents'), what)
    if size is None:
        raise InvalidSceneError(f'{what} has no size (full edge lengths) or half_extents')
    key = 'size' if 'size' in merged else 'half_extents'
    half = finite_vector(size, 3, f'{what} {key}')
    if np.any(half <= 0.0):  # named as the file wrote it (Box would say half_extents)
        raise InvalidSceneError(f'{what}: {key} must be 3 positive numbers, got '
                                f'{half.tolist()}')
    if key == 'size':
        half = 0.5 * half
    quat = one_of(merged, ('quaternion', 'orientation'), what)
    rpy = merged.get('rpy')
    if quat is not None and rpy is not None:
        raise InvalidSceneError(f'{what}: give a quaternion or rpy, not both')
    rotation = np.eye(3)
    if quat is not None:
        w, x, y, z = finite_vector(quat, 4, f'{what} quaternion (w x y z)')
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if norm < 1e-9:
            raise InvalidSceneError(f'{what}: quaternion is zero')
        rotation = pin.Quaternion(w / norm, x / norm, y / norm, z / norm).matrix()
    elif rpy is not None:
        rotation = pin.rpy.rpyToMatrix(*finite_vector(rpy, 3, f'{what} rpy'))
    return Box(name, finite_vector(position, 3, f'{what} position'), half, rotation)


def read_scene_yaml(path: str | os.PathLike):
    """Return the parsed YAML of a scene file, or InvalidSceneError naming the file."""
    import yaml  # only scene files need it
    try:
        with open(path, encoding='utf-8') as fh:
            return yaml.safe_load(fh)
    except UnicodeDecodeError as exc:
        raise InvalidSceneError(f'cannot read scene {os.fspath(path)}: not UTF-8 text (byte '
                                f'{exc.start}); a scene is a YAML file') from exc
    except (OSError, yaml.YAMLError, ValueError, IndexError, TypeError, OverflowError) as exc:
        # What PyYAML raises besides YAMLError: ValueError for a date 2001-02-30, IndexError
        # for a bare '!!float'.
        raise InvalidSceneError(f'cannot read scene {os.fspath(path)}: {exc}') from exc
    except RecursionError:                                  # '[[[[...' nested too deep
        raise InvalidSceneError(f'cannot read scene {os.fspath(path)}: its YAML nests too '
                                'deep') from None


def load_scene_file(path: str | os.PathLike, parse: Callable):
    """``parse(data, name=<file stem>)`` of a scene file; its errors name the file."""
    data = read_scene_yaml(path)
    stem = os.path.splitext(os.path.basename(os.fspath(path)))[0]
    try:
        return parse(data, name=stem)
    except InvalidSceneError as exc:
        raise InvalidSceneError(f'{os.fspath(path)}: {exc}') from exc
