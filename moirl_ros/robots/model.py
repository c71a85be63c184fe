"""Robot models by name: the project's own iiwa14, or an example-robot-data arm."""

from __future__ import annotations

from dataclasses import dataclass, field
import functools
from typing import Callable

from moirl_ros.core.errors import UnknownRobotError
from moirl_ros.robots import iiwa14
from moirl_ros.robots.geometry import add_scene, Capsule, Scene
import numpy as np
import pinocchio as pin

#: Default capsule radius for example-robot-data arms (their meshes are not used), m.
DEFAULT_CAPSULE_RADIUS = 0.05


@dataclass(frozen=True)
class RobotModel:
    """A fixed-base arm: Pinocchio model, end-effector frame, collision capsules.

    Attributes:
        name: robot name as given to :func:`load_robot`.
        model: Pinocchio model, nq = nv = number of actuated joints.
        ee_frame: name of the end-effector frame in ``model``.
        capsules: collision capsules, base to tip (the last ones cover the wrist).
        joint_names: (nq,) actuated joint names, in configuration order.
        q_home: (nq,) a collision-free home configuration (rad).
        urdf: the URDF the model was built from, if the project generated it.
    """

    name: str
    model: pin.Model
    ee_frame: str
    capsules: tuple[Capsule, ...]
    joint_names: tuple[str, ...]
    q_home: np.ndarray
    urdf: str | None = None
    _mjcf: Callable[..., str] | None = field(default=None, repr=False)

    @property
    def nq(self) -> int:
        """Configuration dimension."""
        return self.model.nq

    @property
    def ee_frame_id(self) -> int:
        """Pinocchio frame index of :attr:`ee_frame`."""
        return self.model.getFrameId(self.ee_frame)

    def joint_order_problem(self, names) -> str | None:
        """Why values listed for ``names`` cannot be read in this robot's configuration order.

        Such values: a scene's start, its demonstrations. None if they can.
        """
        if tuple(names) == self.joint_names:
            return None
        return (f'joint names {list(names)} are not those of robot {self.name!r} in its '
                f'order: {list(self.joint_names)}')

    def outside_position_limits(self, q, *, tolerance: float = 0.0) -> np.ndarray:
        """(..., nq) bool: which joints of configurations ``q`` (..., nq) exceed their limits.

        Outside their position limits by more than ``tolerance`` (rad).
        """
        q = np.asarray(q, dtype=float)
        lo, hi = self.model.lowerPositionLimit, self.model.upperPositionLimit
        return (q < lo - tolerance) | (q > hi + tolerance)

    def joint_limit_problem(self, q, *, tolerance: float = 0.0) -> str | None:
        """Which joints of configuration ``q`` (nq,) lie outside their position limits.

        Outside by more than ``tolerance`` (rad), with value and limits, or None if none does.
        """
        q = np.asarray(q, dtype=float)
        lo, hi = self.model.lowerPositionLimit, self.model.upperPositionLimit
        outside = np.flatnonzero(self.outside_position_limits(q, tolerance=tolerance))
        if not outside.size:
            return None
        return ', '.join(f'{self.joint_names[i]} {q[i]:g} rad not in [{lo[i]:.4g}, {hi[i]:.4g}]'
                         for i in outside)

    def mjcf(self, scene: Scene | None = None, *, timestep: float = 0.001,
             contacts: bool = True) -> str:
        """Return the MuJoCo MJCF of the robot with torque actuators, optionally with a scene.

        Args:
            scene: obstacle boxes and goal to add, or None for the bare robot.
            timestep: simulation step (s).
            contacts: whether link capsules collide with the scene's boxes.

        Returns:
            The MJCF document (actuators named like the joints, ``ctrlrange`` = effort limits).

        Raises:
            NotImplementedError: the robot has no project-owned MJCF (example-robot-data arms).
        """
        if self._mjcf is None:
            raise NotImplementedError(
                f'robot {self.name!r} has no MuJoCo model in moirl_ros: only '
                f'{", ".join(MJCF_ROBOTS)} can be simulated')
        xml = self._mjcf(timestep=timestep, contacts=contacts)
        if scene is not None:
            xml = add_scene(xml, boxes=scene.boxes, goal=scene.goal)
        return xml


def _segment_capsule(name: str, link: str, joint: int, frame: int, start: np.ndarray,
                     end: np.ndarray, radius: float) -> Capsule:
    """Capsule around the segment start -> end, both (3,) in the joint frame."""
    axis = end - start
    length = float(np.linalg.norm(axis))
    rot = np.eye(3)
    if length > 1e-9:
        z = axis / length
        # Any rotation taking e_z onto z; its roll about z does not change the capsule.
        rot = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), z).matrix()
    return Capsule(name, link, joint, frame, pin.SE3(rot, 0.5 * (start + end)), radius, length)


def _load_iiwa14() -> RobotModel:
    urdf = iiwa14.urdf()
    model = pin.buildModelFromXML(urdf)
    capsules = [Capsule(iiwa14.BASE_LINK + '_capsule', iiwa14.BASE_LINK, 0,
                        model.getFrameId(iiwa14.BASE_LINK),
                        pin.SE3(np.eye(3),
                                np.array([0.0, 0.0, iiwa14.BASE_CAPSULE['length'] / 2])),
                        iiwa14.BASE_CAPSULE['radius'], iiwa14.BASE_CAPSULE['length'])]
    for spec in iiwa14.LINKS:
        capsules.append(Capsule(
            spec.link + '_capsule', spec.link, model.getJointId(spec.joint),
            model.getFrameId(spec.link),
            pin.SE3(np.eye(3), np.array([0.0, 0.0, spec.capsule_length / 2])),
            spec.capsule_radius, spec.capsule_length))
    return RobotModel(name=iiwa14.NAME, model=model, ee_frame=iiwa14.EE_FRAME,
                      capsules=tuple(capsules), joint_names=iiwa14.joint_names(),
                      q_home=iiwa14.Q_HOME.copy(), urdf=urdf, _mjcf=iiwa14.mjcf)


@dataclass(frozen=True)
class _ErdArm:
    """How to turn an example-robot-data robot into a fixed-base arm."""

    erd_name: str
    ee_frame: str
    locked_joints: tuple[str, ...] = ()


_ERD_ARMS = {
    'panda': _ErdArm('panda', 'panda_hand_tcp', ('panda_finger_joint1', 'panda_finger_joint2')),
    'ur3': _ErdArm('ur3', 'tool0'),
    'ur5': _ErdArm('ur5', 'tool0'),
    'ur10': _ErdArm('ur10', 'tool0'),
    'xarm7': _ErdArm('xarm7', 'link_eef'),
}


def _load_erd(name: str) -> RobotModel:
    import example_robot_data  # local: ~0.5 s import + parse, only when asked for

    spec = _ERD_ARMS[name]
    robot = example_robot_data.load(spec.erd_name)
    full, q0 = robot.model, np.asarray(robot.q0, dtype=float).copy()
    lock_ids = [full.getJointId(j) for j in spec.locked_joints]
    model = pin.buildReducedModel(full, lock_ids, q0) if lock_ids else full
    keep = [i for i in range(1, full.njoints) if i not in lock_ids]
    q_home = np.concatenate([q0[full.idx_qs[i]:full.idx_qs[i] + full.nqs[i]] for i in keep])
    data = model.createData()
    pin.framesForwardKinematics(model, data, q_home)
    capsules = []
    for j in range(1, model.njoints):
        children = [c for c in range(j + 1, model.njoints) if model.parents[c] == j]
        if children:
            end_world = data.oMi[children[0]].translation
        else:
            end_world = data.oMf[model.getFrameId(spec.ee_frame)].translation
        iMo = data.oMi[j].inverse()
        link = model.names[j]
        capsules.append(_segment_capsule(
            f'{link}_capsule', link, j, model.getFrameId(link) if model.existFrame(link) else 0,
            np.zeros(3), iMo.act(end_world), DEFAULT_CAPSULE_RADIUS))
    return RobotModel(name=name, model=model, ee_frame=spec.ee_frame, capsules=tuple(capsules),
                      joint_names=tuple(model.names[j] for j in range(1, model.njoints)),
                      q_home=q_home)


_LOADERS: dict[str, Callable[[], RobotModel]] = {iiwa14.NAME: _load_iiwa14}
_LOADERS.update({name: functools.partial(_load_erd, name) for name in _ERD_ARMS})
#: Robots :meth:`RobotModel.mjcf` works for.
MJCF_ROBOTS = (iiwa14.NAME,)
#: Aliases accepted by :func:`load_robot`.
ALIASES = {'iiwa': iiwa14.NAME, 'kuka': iiwa14.NAME, 'kuka_iiwa14': iiwa14.NAME}


def known_robots() -> tuple[str, ...]:
    """Names :func:`load_robot` accepts (aliases excluded)."""
    return tuple(_LOADERS)


def canonical_robot_name(name: str) -> str:
    """Return the name :func:`load_robot` knows a robot by ('KUKA' and 'iiwa' -> 'iiwa14')."""
    key = str(name).lower()
    return ALIASES.get(key, key)


def load_robot(name: str) -> RobotModel:
    """Load a robot by name; nothing is downloaded.

    Args:
        name: ``'iiwa14'`` (aliases ``'iiwa'``, ``'kuka'``), or an example-robot-data arm:
            ``'panda'`` (fingers locked), ``'ur3'``, ``'ur5'``, ``'ur10'``, ``'xarm7'``.

    Returns:
        A fresh :class:`RobotModel` (its Pinocchio model is not shared with other calls).

    Raises:
        UnknownRobotError: the name is not known; the message lists the known names.
    """
    loader = _LOADERS.get(canonical_robot_name(name))
    if loader is None:
        raise UnknownRobotError(
            f'unknown robot {name!r}; known robots: {", ".join(known_robots())} '
            f'(aliases: {", ".join(sorted(ALIASES))})')
    return loader()
