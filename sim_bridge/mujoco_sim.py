"""A torque-controlled MuJoCo simulation of an arm among box obstacles (no ROS in here).

:class:`MujocoSim` wraps one ``MjModel``/``MjData`` built from the robot's MJCF
(:meth:`moirl_ros.robots.RobotModel.mjcf`) plus a scene (boxes, goal). Two control modes:

* torque mode (:meth:`MujocoSim.apply`): the validated torque is written to ``ctrl`` and held
  (zero-order hold) while :meth:`MujocoSim.step` advances MuJoCo in one C call
  (``mj_step(..., nstep=n)``), so a batch of steps costs almost no Python;
* hold mode (:meth:`MujocoSim.hold`): a gravity-compensated PD about a fixed configuration,
  evaluated at every physics step as computed torque ``tau = M(q) (wn^2 (q* - q) - 2 wn v) +
  b(q, v)`` (``b`` = Coriolis + gravity), so holding is exact even with fast distal links.

MuJoCo clamps every torque to the actuator's ``ctrlrange`` (the robot's effort limits); the
applied (clamped) torque is what :meth:`MujocoSim.state` reports.

Offscreen rendering picks ``MUJOCO_GL`` on import when it is unset: ``egl`` if libEGL is
found, else ``osmesa`` if libOSMesa is found. Set it yourself before importing mujoco to
choose another backend.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import ctypes.util
from dataclasses import dataclass
import math
import os

if 'MUJOCO_GL' not in os.environ:
    # MuJoCo reads MUJOCO_GL once, when its GL module is imported: decide before that.
    if ctypes.util.find_library('EGL'):
        os.environ['MUJOCO_GL'] = 'egl'
    elif ctypes.util.find_library('OSMesa'):
        os.environ['MUJOCO_GL'] = 'osmesa'

from moirl_ros.core.errors import (  # noqa: E402
    InvalidCommandError, InvalidOptionsError, InvalidSceneError, RenderError)
from moirl_ros.robots import load_robot, RobotModel, Scene  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

#: Prefix of the obstacle geoms written by moirl_ros.robots.add_scene.
OBSTACLE_PREFIX = 'obstacle_'
#: Colours of end-effector paths in :meth:`MujocoSim.render`, RGBA.
PATH_COLOURS = ((0.9, 0.1, 0.1, 1.0), (0.1, 0.4, 0.95, 1.0), (0.1, 0.7, 0.2, 1.0),
                (0.8, 0.2, 0.8, 1.0), (0.95, 0.7, 0.0, 1.0))


@dataclass(frozen=True)
class SimState:
    """A snapshot of the simulation.

    Attributes:
        time: simulated time since the last reset (s).
        q: (nq,) joint positions (rad).
        v: (nq,) joint velocities (rad/s).
        tau: (nq,) torque applied during the last step, after clamping to the effort limits
            (N m).
        ee_position: (3,) end-effector (tool flange) position in the world (m).
    """

    time: float
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    ee_position: np.ndarray


@dataclass(frozen=True)
class Contact:
    """A robot-obstacle contact.

    Attributes:
        robot_geom: name of the robot geom (a link capsule).
        obstacle: name of the obstacle box as in the scene (without ``obstacle_``).
        penetration: depth (m), >= 0.
    """

    robot_geom: str
    obstacle: str
    penetration: float


class MujocoSim:
    """MuJoCo simulation of a torque-controlled arm, its obstacle boxes and goal.

    Args:
        robot: robot model, or its name for :func:`moirl_ros.robots.load_robot`.
        scene: obstacles and goal, or None for the bare robot.
        q0: (nq,) start configuration (rad); default the robot's home configuration.
        timestep: physics step (s).
        hold_frequency: natural frequency of the critically damped hold (Hz).

    Raises:
        InvalidSceneError: q0 has the wrong length or is not finite, or the scene is
            malformed.
        InvalidOptionsError: timestep or hold_frequency not positive and finite.
        NotImplementedError: the robot has no MJCF in moirl_ros.
    """

    def __init__(self, robot: RobotModel | str = 'iiwa14', scene: Scene | None = None, *,
                 q0: Sequence[float] | np.ndarray | None = None, timestep: float = 0.001,
                 hold_frequency: float = 5.0) -> None:
        for label, value in (('timestep', timestep), ('hold_frequency', hold_frequency)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InvalidOptionsError(f'{label} must be positive and finite, got {value!r}')
        self.robot = load_robot(robot) if isinstance(robot, str) else robot
        self.joint_names: tuple[str, ...] = tuple(self.robot.joint_names)
        self.nq = len(self.joint_names)
        self._build(scene if scene is not None else Scene(), float(timestep))
        self.effort_limits = np.array(self.model.actuator_ctrlrange[:, 1], dtype=float)
        self._wn = 2.0 * math.pi * float(hold_frequency)
        # Preallocated buffers of the per-step hold loop: no allocation per physics step.
        self._acc = np.zeros(self.nq)
        self._mq = np.zeros(self.nq)
        self._q_hold = np.zeros(self.nq)
        self._holding = True
        self.reset(self.robot.q_home if q0 is None else q0)

    # ------------------------------------------------------------------ properties
    @property
    def timestep(self) -> float:
        """Physics step (s)."""
        return float(self.model.opt.timestep)

    @property
    def time(self) -> float:
        """Simulated time since the last reset (s)."""
        return float(self.data.time)

    @property
    def holding(self) -> bool:
        """True in hold mode (gravity-compensated PD), False in torque mode."""
        return self._holding

    @property
    def goal(self) -> np.ndarray | None:
        """(3,) goal position, or None when the scene has no goal."""
        return None if self.scene.goal is None else np.asarray(self.scene.goal, dtype=float)

    def steps_per_period(self, period: float) -> int:
        """Return the number of physics steps in one control period.

        Args:
            period: control period (s); must be a whole multiple of :attr:`timestep`.

        Returns:
            period / timestep as an int >= 1.

        Raises:
            InvalidOptionsError: the period is not positive or not a multiple of the timestep.
        """
        if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
            raise InvalidOptionsError(f'control period must be positive, got {period!r}')
        ratio = period / self.timestep
        n = round(ratio)
        if n < 1 or abs(ratio - n) > 1e-6 * max(1.0, ratio):
            raise InvalidOptionsError(
                f'control period {period} s is not a whole multiple of the physics timestep '
                f'{self.timestep} s (ratio {ratio:.6g})')
        return int(n)

    # ------------------------------------------------------------------ control
    def reset(self, q0: Sequence[float] | np.ndarray) -> None:
        """Put the arm at rest at ``q0``, time 0, in hold mode about ``q0``.

        Args:
            q0: (nq,) configuration (rad).

        Raises:
            InvalidSceneError: wrong length, non-finite values or outside the joint limits.
        """
        q = self._vector(q0, 'start configuration', InvalidSceneError)
        # Beyond a limit the joint constraint throws the arm about (MuJoCo: 'Nan, Inf or huge
        # value in QACC') while the scene still reports the impossible start.
        if problem := self.robot.joint_limit_problem(q):
            raise InvalidSceneError(f'start configuration is outside the joint limits: {problem}')
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q
        self.data.qvel[:] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self.hold(q)
        # Gravity compensation from the first step on: actuator_force reads b(q0, 0).
        self.data.ctrl[:] = self.data.qfrc_bias
        mujoco.mj_forward(self.model, self.data)

    def apply(self, torque: Sequence[float] | np.ndarray) -> np.ndarray:
        """Switch to torque mode with ``torque`` held until the next call.

        Args:
            torque: (nq,) joint torques (N m), in :attr:`joint_names` order; values beyond the
                effort limits are clamped by MuJoCo.

        Returns:
            (nq,) the validated torque as floats (before clamping).

        Raises:
            InvalidCommandError: wrong length, or a NaN/inf value (the message names it); the
                previous torque or hold stays in force.
        """
        tau = self._vector(torque, 'torque', InvalidCommandError)
        self.data.ctrl[:] = tau
        self._holding = False
        return tau

    def hold(self, q: Sequence[float] | np.ndarray | None = None) -> None:
        """Switch to hold mode: gravity-compensated PD about ``q`` (default: where it is now).

        Args:
            q: (nq,) configuration to hold (rad), or None for the current one.

        Raises:
            InvalidCommandError: wrong length or non-finite values.
        """
        self._q_hold[:] = self.data.qpos if q is None else self._vector(
            q, 'hold position', InvalidCommandError)
        self._holding = True

    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` steps with the current command.

        Args:
            n: number of steps (>= 0).
        """
        if n <= 0:
            return
        m, d = self.model, self.data
        if not self._holding:
            mujoco.mj_step(m, d, nstep=int(n))  # one C call: no Python per step
            return
        wn2, two_wn = self._wn * self._wn, 2.0 * self._wn
        acc, mq, qh = self._acc, self._mq, self._q_hold
        for _ in range(int(n)):
            mujoco.mj_step1(m, d)  # kinematics, M(q) and b(q, v) of this step
            np.subtract(qh, d.qpos, out=acc)
            acc *= wn2
            acc -= two_wn * d.qvel
            mujoco.mj_mulM(m, d, mq, acc)
            np.add(mq, d.qfrc_bias, out=d.ctrl)
            mujoco.mj_step2(m, d)

    def set_scene(self, scene: Scene | None) -> bool:
        """Simulate other boxes and goal from here on, the arm's state kept.

        Boxes that only moved (same names, order and sizes) and a goal that only moved are
        moved in place; any other change rebuilds the MuJoCo model, with the arm's positions,
        velocities, command, hold mode and time carried over.

        Args:
            scene: the new boxes and goal, or None for the bare robot.

        Returns:
            True when the model was rebuilt, False when geoms were only moved.

        Raises:
            InvalidSceneError: the scene is malformed (duplicate box names).
        """
        scene = scene if scene is not None else Scene()
        old = self.scene
        same_boxes = (len(old.boxes) == len(scene.boxes) and all(
            a.name == b.name and np.array_equal(a.half_extents, b.half_extents)
            for a, b in zip(old.boxes, scene.boxes)))
        if same_boxes and (old.goal is None) == (scene.goal is None):
            m = self.model
            for box in scene.boxes:
                g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, OBSTACLE_PREFIX + box.name)
                m.geom_pos[g] = box.position
                m.geom_quat[g] = box.quaternion_wxyz
            if scene.goal is not None:
                m.site_pos[self._goal_site] = np.asarray(scene.goal, dtype=float)
            self.scene = scene
            mujoco.mj_forward(m, self.data)
            return False
        old_d = self.data
        self._build(scene, self.timestep)
        d = self.data
        d.qpos[:] = old_d.qpos
        d.qvel[:] = old_d.qvel
        d.qacc_warmstart[:] = old_d.qacc_warmstart
        d.ctrl[:] = old_d.ctrl
        d.time = old_d.time
        mujoco.mj_forward(self.model, d)
        return True

    def _build(self, scene: Scene, timestep: float) -> None:
        """Make model and data of the robot in ``scene``, and the indices read from them."""
        m = mujoco.MjModel.from_xml_string(self.robot.mjcf(scene, timestep=timestep))
        if m.nq != self.nq or m.nu != self.nq:
            raise InvalidSceneError(f'MJCF of {self.robot.name!r} has nq={m.nq}, nu={m.nu}; '
                                    f'expected {self.nq} joints and actuators')
        ee_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, self.robot.ee_frame)
        if ee_site < 0:
            raise InvalidSceneError(f'MJCF has no end-effector site {self.robot.ee_frame!r}')
        floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, 'floor')
        if floor >= 0:
            # The MJCF's default geom colour (the robot's orange) would tint the floor texture.
            m.geom_rgba[floor] = (1.0, 1.0, 1.0, 1.0)
        self.model, self.data, self.scene = m, mujoco.MjData(m), scene
        self._ee_site = ee_site
        self._goal_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, 'goal')
        self._robot_geoms = np.array([m.geom_bodyid[g] != 0 for g in range(m.ngeom)])
        self._obstacle_names = {g: m.geom(g).name[len(OBSTACLE_PREFIX):]
                                for g in range(m.ngeom)
                                if m.geom(g).name.startswith(OBSTACLE_PREFIX)}

    # ------------------------------------------------------------------ observation
    def state(self) -> SimState:
        """Return the current state, as copies.

        Returns:
            A :class:`SimState`; ``ee_position`` is the flange position at the current ``q``.
        """
        mujoco.mj_kinematics(self.model, self.data)  # site_xpos of the current qpos
        d = self.data
        return SimState(time=float(d.time), q=d.qpos.copy(), v=d.qvel.copy(),
                        tau=d.actuator_force.copy(), ee_position=d.site_xpos[self._ee_site].copy())

    def ee_position(self, q: Sequence[float] | np.ndarray | None = None) -> np.ndarray:
        """(3,) end-effector position at ``q`` (default the current configuration)."""
        if q is None:
            return self.state().ee_position
        d = mujoco.MjData(self.model)
        d.qpos[:] = self._vector(q, 'configuration', InvalidCommandError)
        mujoco.mj_kinematics(self.model, d)
        return d.site_xpos[self._ee_site].copy()

    def contacts(self) -> list[Contact]:
        """Robot-obstacle contacts found by MuJoCo's collision detection of the last step.

        MuJoCo detects contacts at the start of a step, so this describes the state one
        physics step (1 ms) ago; after :meth:`reset` it describes the start state.

        Returns:
            One :class:`Contact` per penetrating robot geom - obstacle pair.
        """
        out = []
        d = self.data
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom[0]), int(c.geom[1])
            if g2 in self._obstacle_names and self._robot_geoms[g1]:
                robot, box = g1, g2
            elif g1 in self._obstacle_names and self._robot_geoms[g2]:
                robot, box = g2, g1
            else:
                continue
            if c.dist < 0.0:
                out.append(Contact(self.model.geom(robot).name, self._obstacle_names[box],
                                   float(-c.dist)))
        return out

    def in_collision(self) -> bool:
        """Return True when any robot geom penetrates an obstacle box (see :meth:`contacts`)."""
        return bool(self.contacts())

    def max_penetration(self) -> float:
        """Deepest robot-obstacle penetration (m), 0 without contact."""
        return max((c.penetration for c in self.contacts()), default=0.0)

    # ------------------------------------------------------------------ pictures
    def image(self, *, width: int = 640, height: int = 480,
              paths: Mapping[str, np.ndarray] | Sequence[np.ndarray] = (),
              colours: Sequence[Sequence[float]] | None = None, path_radius: float = 0.006,
              azimuth: float = 135.0, elevation: float = -25.0, distance: float = 1.8,
              lookat: Sequence[float] | None = None) -> np.ndarray:
        """Render the arm, boxes, goal and optional end-effector paths offscreen.

        Args:
            width: image width (px), <= 1280 (the MJCF's offscreen buffer).
            height: image height (px), <= 960.
            paths: end-effector paths, each (N, 3) world positions, drawn as thin tubes in
                distinct colours; a mapping's keys are only labels.
            colours: RGBA in [0, 1] per path; default :data:`PATH_COLOURS` in turn.
            path_radius: tube radius (m).
            azimuth: camera azimuth (deg).
            elevation: camera elevation (deg), negative looks down.
            distance: camera distance to ``lookat`` (m).
            lookat: (3,) point the camera looks at; default between the goal and a point in
                front of the base (where the arm works), so arm, boxes and paths fill the view.

        Returns:
            (height, width, 3) uint8 RGB image.

        Raises:
            RenderError: no working OpenGL backend (MUJOCO_GL), or a path is malformed.
        """
        m, d = self.model, self.data
        if lookat is None:
            goal = self.goal if self.goal is not None else np.array([0.5, 0.0, 0.5])
            lookat = 0.5 * (np.array([0.3, 0.0, 0.4]) + goal)
        items = list(paths.values()) if isinstance(paths, Mapping) else list(paths)
        arrays = []
        for i, p in enumerate(items):
            arr = np.asarray(p, dtype=float)
            if arr.ndim != 2 or arr.shape[1] != 3 or not np.isfinite(arr).all():
                raise RenderError(f'path {i} must be a finite (N, 3) array, got shape '
                                  f'{arr.shape}')
            arrays.append(arr)
        palette = [tuple(c) for c in (PATH_COLOURS if colours is None else colours)]
        if not palette or any(len(c) != 4 for c in palette):
            raise RenderError(f'colours must be RGBA quadruples, got {colours!r}')
        try:
            renderer = mujoco.Renderer(m, height=int(height), width=int(width))
        except Exception as exc:  # backend-specific errors (ImportError, EGL/GL errors)
            raise RenderError(
                f'offscreen rendering failed with MUJOCO_GL={os.environ.get("MUJOCO_GL")!r}: '
                f'{exc}. Install libegl1 + libegl-mesa0 (MUJOCO_GL=egl) or libosmesa6 '
                '(MUJOCO_GL=osmesa)') from exc
        try:
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            cam.azimuth, cam.elevation, cam.distance = azimuth, elevation, distance
            cam.lookat[:] = lookat
            mujoco.mj_kinematics(m, d)
            renderer.update_scene(d, camera=cam)
            scn = renderer.scene
            for k, arr in enumerate(arrays):
                rgba = np.array(palette[k % len(palette)], dtype=np.float32)
                # Subsample long paths: the scene holds at most scn.maxgeom geoms.
                stride = max(1, math.ceil(len(arr) / max(1, (scn.maxgeom - scn.ngeom) //
                                                         max(1, len(arrays)) - 1)))
                pts = arr[::stride] if stride > 1 else arr
                if stride > 1 and not np.array_equal(pts[-1], arr[-1]):
                    pts = np.vstack([pts, arr[-1]])
                for a, b in zip(pts[:-1], pts[1:]):
                    if scn.ngeom >= scn.maxgeom:
                        break
                    if np.linalg.norm(b - a) < 1e-9:
                        continue
                    g = scn.geoms[scn.ngeom]
                    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3),
                                        np.zeros(3), np.eye(3).ravel(), rgba)
                    mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, path_radius, a, b)
                    scn.ngeom += 1
            return renderer.render().copy()
        finally:
            renderer.close()

    def render(self, path: str | os.PathLike, **options) -> str:
        """Write :meth:`image` to a PNG file.

        Args:
            path: output file (parent directories must exist).
            **options: keyword options of :meth:`image`.

        Returns:
            The path written, as a str.

        Raises:
            RenderError: as :meth:`image`, or the file cannot be written.
        """
        img = self.image(**options)
        try:
            from PIL import Image
            Image.fromarray(img).save(os.fspath(path), format='PNG')
        except OSError as exc:
            raise RenderError(f'cannot write {path}: {exc}') from exc
        return os.fspath(path)

    # ------------------------------------------------------------------ helpers
    def _vector(self, values, label: str, error: type[Exception]) -> np.ndarray:
        """Validate a (nq,) finite vector; raise ``error`` naming ``label`` and the joint."""
        try:
            arr = np.asarray(values, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise error(f'{label} is not numeric: {values!r}') from exc
        if arr.shape != (self.nq,):
            raise error(f'{label} has {arr.size} values, expected {self.nq} '
                        f'({", ".join(self.joint_names)})')
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            i = int(bad[0])
            raise error(f'{label}[{i}] ({self.joint_names[i]}) is {float(arr[i])!r}: '
                        'every value must be finite')
        return arr
