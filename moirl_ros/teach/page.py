"""The teaching page: a viser server drawing the arm, the scene and the paths, with buttons.

:class:`TeachPage` owns the viser server and one drawing thread (``rate_hz``); everything it
draws is set from any thread (``set_*``) and drawn at the next frame. What the person does
(buttons, the handle, dragging the goal or a box) reaches the caller through the callbacks of
:class:`PageCallbacks`. No ROS in here (docs/teaching.md#the-page).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
import threading
import time

from moirl_ros.robots import RobotModel
from moirl_ros.robots.geometry import Box
import numpy as np
import pinocchio as pin
import trimesh
import viser

__all__ = ['BUTTONS', 'PageCallbacks', 'TeachPage', 'capsule_poses', 'ee_path']

#: The teaching cycle's buttons, in page order.
BUTTONS = ('Record', 'Stop', 'Learn', 'Execute', 'Reset', 'Undo')
#: Arm colours by who holds it: the MPC, the person, nobody (sim_node's hold).
ARM_COLOURS = {'mpc': (70, 120, 220), 'person': (240, 150, 40), 'none': (150, 150, 150)}
PATH_COLOURS = {'plan': (40, 170, 90), 'take': (230, 120, 30), 'execution': (60, 90, 220)}
BOX_COLOUR = (200, 70, 60)
GOAL_COLOUR = (30, 200, 80)
#: Paths are drawn through this many points (a 60 s take at 100 Hz has 6,000).
PATH_POINTS = 200
#: A path is sent to the page at most this often (s).
PATH_PERIOD_S = 0.1


@dataclass(frozen=True)
class PageCallbacks:
    """What the page reports; each is called from viser's thread and must return quickly.

    Attributes:
        button: a button was clicked, with its name (one of :data:`BUTTONS`).
        grab: the person grabbed the handle.
        handle: the handle moved to (3,) world position (m), orientation (4,) (w, x, y, z).
        release: the person let the handle go.
        move_goal: the goal was dragged to (3,) (m).
        move_box: box ``name`` was dragged to (3,) (m).
    """

    button: Callable[[str], None]
    grab: Callable[[], None]
    handle: Callable[[np.ndarray, np.ndarray], None]
    release: Callable[[], None]
    move_goal: Callable[[np.ndarray], None]
    move_box: Callable[[str, np.ndarray], None]


def capsule_poses(robot: RobotModel, data: pin.Data,
                  q: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """World (position (3,), quaternion wxyz (4,)) of each capsule of ``robot`` at ``q``."""
    pin.forwardKinematics(robot.model, data, q)
    poses = []
    for capsule in robot.capsules:
        oMc = data.oMi[capsule.parent_joint] * capsule.placement
        x, y, z, w = pin.Quaternion(oMc.rotation).coeffs()
        poses.append((oMc.translation.copy(), np.array([w, x, y, z])))
    return poses


def ee_path(robot: RobotModel, data: pin.Data, qs: np.ndarray) -> np.ndarray:
    """(K, 3) end-effector positions of configurations ``qs`` (K, nq)."""
    out = np.empty((len(qs), 3))
    frame = robot.ee_frame_id
    for k, q in enumerate(qs):
        pin.framesForwardKinematics(robot.model, data, q)
        out[k] = data.oMf[frame].translation
    return out


def _segments(points: np.ndarray) -> np.ndarray:
    """(PATH_POINTS - 1, 2, 3) line segments through (N, 3) points, resampled by index.

    Always as many segments, so that a path is updated in place.
    """
    index = np.linspace(0.0, len(points) - 1.0, PATH_POINTS)
    resampled = np.stack([np.interp(index, np.arange(len(points)), points[:, i])
                          for i in range(3)], axis=1).astype(np.float32)
    return np.stack([resampled[:-1], resampled[1:]], axis=1)


class TeachPage:
    """The page on http://host:port (docs/teaching.md#the-page).

    Args:
        robot: the robot drawn (its collision capsules, as the costs see it).
        callbacks: what the person does on the page.
        host: bind address (loopback by default; 0.0.0.0 opens the page to the network).
        port: TCP port.
        rate_hz: frames per second of the drawing thread.
    """

    def __init__(self, robot: RobotModel, callbacks: PageCallbacks, *, host: str = '127.0.0.1',
                 port: int = 8080, rate_hz: float = 30.0):
        self.robot = robot
        self._cb = callbacks
        self._period = 1.0 / rate_hz
        self._lock = threading.Lock()
        self._data = pin.Data(robot.model)
        self._q: np.ndarray | None = None
        self._holder = 'none'
        self._q_sent: np.ndarray | None = None
        self._holder_sent = ''
        self._dragging = False
        self._paths: dict[str, np.ndarray] = {}
        self._dirty_paths: set[str] = set()
        self._path_sent: dict[str, float] = {}
        self._scene_boxes: tuple[Box, ...] | None = None
        self._scene_goal: np.ndarray | None = None
        self._scene_dirty = False
        self._edit_scene = False
        self.frames = 0            # frames drawn since start (the bench reads it)
        self.server = viser.ViserServer(host=host, port=port, label='moirl teach', verbose=False)
        self._build()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name='teach-page', daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ building
    def _build(self) -> None:
        s = self.server
        # Shadows and the environment map cost software WebGL a 5 s stall (STACK.md).
        s.scene.configure_default_lights(cast_shadow=False)
        s.scene.configure_environment_map(hdri=None)
        s.scene.set_up_direction('+z')
        s.initial_camera.position = (1.6, -1.6, 1.3)
        s.initial_camera.look_at = (0.3, 0.0, 0.5)
        s.scene.add_grid('/grid', width=2.0, height=2.0, cell_size=0.1, position=(0, 0, 0))
        self._links = []
        for capsule in self.robot.capsules:
            mesh = trimesh.creation.capsule(height=capsule.length, radius=capsule.radius,
                                            count=[12, 12])
            self._links.append(s.scene.add_mesh_simple(
                f'/robot/{capsule.name}', mesh.vertices, mesh.faces,
                color=ARM_COLOURS['none'], cast_shadow=False, receive_shadow=False))
        self._handle = s.scene.add_transform_controls('/handle', scale=0.18, depth_test=False)
        self._handle.on_update(self._on_handle)
        self._goal_gizmo = None
        self._box_gizmos: dict[str, viser.TransformControlsHandle] = {}
        self._path_handles: dict[str, object] = {}

        gui = s.gui
        # The share button opens a tunnel through viser's public server: not from here.
        gui.configure_theme(control_width='large', show_share_button=False)
        with gui.add_folder('Teach'):
            self.status = gui.add_markdown('**idle**: the simulator holds the arm')
            self.buttons = {}
            for name, hint in zip(BUTTONS, (
                    'take the arm and record a take', 'end the take: it goes to the learner',
                    'learn on over all takes', 'the MPC runs the task with the current weights',
                    'the arm back at the start', 'back to the weights before')):
                button = gui.add_button(name, hint=hint)
                button.on_click(lambda _event, n=name: self._cb.button(n))
                self.buttons[name] = button
            self.edit_scene = gui.add_checkbox('Edit scene (drag goal and boxes)', False)
            self.edit_scene.on_update(lambda _event: self._set_editing(self.edit_scene.value))
            self.latency = gui.add_markdown('correction -> MPC on new weights: no correction yet')
        with gui.add_folder('Weights'):
            self.console = gui.add_html('<p><i>No weights yet.</i></p>')
            self._curve_box = gui.add_folder('Learning curve')
            self._curve = None
        with gui.add_folder('Log', expand_by_default=False):
            self.log_view = gui.add_markdown('')
        self._log_lines: list[str] = []

    # ------------------------------------------------------------------ from the caller
    def set_joint_positions(self, q: np.ndarray) -> None:
        """Set the arm's configuration (nq,), in the robot's joint order."""
        with self._lock:
            self._q = np.asarray(q, dtype=float)

    def set_holder(self, holder: str) -> None:
        """Set who holds the arm: 'mpc', 'person' or 'none' (the arm's colour says it)."""
        with self._lock:
            self._holder = holder

    def set_path(self, name: str, points: np.ndarray | None) -> None:
        """Set path ``name`` ('plan', 'take', 'execution') through (K, 3) points, or None."""
        with self._lock:
            self._paths[name] = None if points is None else np.asarray(points, dtype=float)
            self._dirty_paths.add(name)

    def set_scene(self, boxes: Sequence[Box], goal: np.ndarray | None) -> None:
        """Set the scene's boxes and goal."""
        with self._lock:
            self._scene_boxes, self._scene_goal = tuple(boxes), goal
            self._scene_dirty = True

    def set_status(self, text: str) -> None:
        """Set the status line (markdown)."""
        self.status.content = text

    def set_latency(self, text: str) -> None:
        """Set the correction latency line."""
        self.latency.content = text

    def set_console(self, html: str) -> None:
        """Set the weights console's HTML (moirl_ros.teach.console)."""
        if self.console.content != html:
            self.console.content = html

    def set_curve(self, iterations: Sequence[float], m2: Sequence[float],
                  cost_gap: Sequence[float]) -> None:
        """Set the learning curve: m2 and the cost gap (%) per iteration."""
        if len(iterations) < 2:
            return
        data = (np.asarray(iterations, float), np.asarray(m2, float),
                100.0 * np.asarray(cost_gap, float))
        if self._curve is None:
            with self._curve_box:
                self._curve = self.server.gui.add_uplot(
                    data, ({'label': 'iteration'},
                           {'label': 'm2', 'stroke': '#2f6fde', 'scale': 'm2'},
                           {'label': 'cost gap %', 'stroke': '#e07b20', 'scale': '%'}),
                    scales={'x': {'time': False}, 'm2': {}, '%': {}},
                    axes=({}, {'scale': 'm2'}, {'scale': '%', 'side': 1}), aspect=1.6)
        else:
            self._curve.data = data

    def log(self, text: str) -> None:
        """Add a line to the page's log, the newest first."""
        self._log_lines.insert(0, f'{time.strftime("%H:%M:%S")} {text}')
        del self._log_lines[12:]
        self.log_view.content = '  \n'.join(self._log_lines)

    def close(self) -> None:
        """Stop drawing and the server."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.server.stop()

    # ------------------------------------------------------------------ the person
    async def _on_handle(self, event) -> None:
        phase = getattr(event, 'phase', 'update')
        position = np.asarray(event.target.position, dtype=float)
        wxyz = np.asarray(event.target.wxyz, dtype=float)
        if phase == 'start':
            self._dragging = True
            self._cb.grab()
        self._cb.handle(position, wxyz)
        if phase == 'end':
            self._dragging = False
            self._cb.release()

    def _set_editing(self, on: bool) -> None:
        with self._lock:
            self._edit_scene = on
            self._scene_dirty = True

    def _scene_gizmos(self) -> None:
        """Goal and box gizmos, shown while the scene is edited."""
        s = self.server
        goal, boxes, editing = self._scene_goal, self._scene_boxes or (), self._edit_scene
        if goal is not None and self._goal_gizmo is None:
            self._goal_gizmo = s.scene.add_transform_controls(
                '/edit/goal', scale=0.15, disable_rotations=True, depth_test=False)

            async def moved(event) -> None:
                if getattr(event, 'phase', 'end') == 'end':
                    self._cb.move_goal(np.asarray(event.target.position, dtype=float))
            self._goal_gizmo.on_update(moved)
        if self._goal_gizmo is not None:
            self._goal_gizmo.visible = editing and goal is not None
            if goal is not None:
                self._goal_gizmo.position = tuple(goal)
        for name in list(self._box_gizmos):
            if name not in {b.name for b in boxes}:
                self._box_gizmos.pop(name).remove()
        for box in boxes:
            gizmo = self._box_gizmos.get(box.name)
            if gizmo is None:
                gizmo = s.scene.add_transform_controls(
                    f'/edit/box_{box.name}', scale=0.15, disable_rotations=True,
                    depth_test=False)

                async def moved(event, name=box.name) -> None:
                    if getattr(event, 'phase', 'end') == 'end':
                        self._cb.move_box(name, np.asarray(event.target.position, dtype=float))
                gizmo.on_update(moved)
                self._box_gizmos[box.name] = gizmo
            gizmo.position = tuple(box.position)
            gizmo.visible = editing

    # ------------------------------------------------------------------ drawing
    def _loop(self) -> None:
        next_frame = time.monotonic()
        while not self._stop.is_set():
            try:
                self._draw()
            except Exception as exc:  # a client leaving mid-frame must not end the page
                self._log_lines.insert(0, f'drawing failed: {exc}')
            next_frame += self._period
            delay = next_frame - time.monotonic()
            if delay < -self._period:   # late by more than a frame: draw the next one now
                next_frame = time.monotonic()
            self._stop.wait(max(0.0, delay))

    def _draw(self) -> None:
        now = time.monotonic()
        with self._lock:
            q, holder = self._q, self._holder
            # A path changes with every plan (100 Hz): sent at most PATH_PERIOD_S apart.
            due = {n for n in self._dirty_paths if now - self._path_sent.get(n, 0.0)
                   >= PATH_PERIOD_S}
            paths = {n: self._paths.get(n) for n in due}
            self._dirty_paths -= due
            self._path_sent.update(dict.fromkeys(due, now))
            scene_dirty, self._scene_dirty = self._scene_dirty, False
        with self.server.atomic():
            # An arm at rest is not sent again: every message costs the browser a frame.
            moved = q is not None and (self._q_sent is None or holder != self._holder_sent
                                       or np.abs(q - self._q_sent).max() > 1e-4)
            if moved:
                self._q_sent, self._holder_sent = q, holder
                colour = ARM_COLOURS[holder]
                for link, (position, wxyz) in zip(self._links, capsule_poses(
                        self.robot, self._data, q)):
                    link.position, link.wxyz = position, wxyz
                    if link.color != colour:
                        link.color = colour
                if not self._dragging:
                    pin.framesForwardKinematics(self.robot.model, self._data, q)
                    pose = self._data.oMf[self.robot.ee_frame_id]
                    x, y, z, w = pin.Quaternion(pose.rotation).coeffs()
                    self._handle.position = tuple(pose.translation)
                    self._handle.wxyz = (w, x, y, z)
            for name, points in paths.items():
                self._draw_path(name, points)
            if scene_dirty:
                self._draw_scene()
        self.frames += 1

    def _draw_path(self, name: str, points: np.ndarray | None) -> None:
        handle = self._path_handles.get(name)
        if points is None or len(points) < 2:
            if handle is not None:
                handle.visible = False
            return
        segments = _segments(points)
        if handle is None:
            self._path_handles[name] = self.server.scene.add_line_segments(
                f'/paths/{name}', segments, PATH_COLOURS[name], thickness=4.0,
                thickness_units='screen')
        else:   # in place: a new scene node per update costs the browser a new geometry
            handle.points = segments
            handle.visible = True

    def _draw_scene(self) -> None:
        s = self.server
        for name in getattr(self, '_box_names', ()):
            s.scene.remove_by_name(f'/scene/box_{name}')
        boxes = self._scene_boxes or ()
        self._box_names = [b.name for b in boxes]
        for box in boxes:
            x, y, z, w = pin.Quaternion(box.rotation).coeffs()
            s.scene.add_box(f'/scene/box_{box.name}', color=BOX_COLOUR,
                            dimensions=tuple(2.0 * box.half_extents), position=tuple(box.position),
                            wxyz=(w, x, y, z), opacity=0.8, cast_shadow=False,
                            receive_shadow=False)
        if self._scene_goal is not None:
            s.scene.add_icosphere('/scene/goal', radius=0.03, color=GOAL_COLOUR,
                                  position=tuple(self._scene_goal), cast_shadow=False)
        self._scene_gizmos()


def moved_box(boxes: Sequence[Box], name: str, position: np.ndarray) -> tuple[Box, ...]:
    """``boxes`` with box ``name`` moved to ``position`` (3,)."""
    return tuple(replace(b, position=np.asarray(position, float)) if b.name == name else b
                 for b in boxes)
