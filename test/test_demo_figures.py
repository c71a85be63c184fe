"""The teaching demo's pictures from a real Kuka demonstration.

The learning-curve / path figure and the MuJoCo scene render with its legend; its warning
about a colliding demonstration.
"""

from moirl_msgs.msg import IrlStatus
from moirl_ros import plots, teaching_demo
from moirl_ros.core.demo import Trajectory
from moirl_ros.core.tasks import get_task
import numpy as np
from PIL import Image
import pytest


@pytest.fixture(scope='module')
def task_and_arrays():
    task = get_task('kuka')
    demo = task.demonstration()
    ee = task.ee_positions(demo)
    return task, {'demo_ee': ee, 'exec_ee': ee + [0.0, 0.02, 0.0], 'exec_xs': demo.xs}


def _pixels_near(img: np.ndarray, rgba, tol: float = 30.0) -> int:
    return int((np.abs(img - 255 * np.asarray(rgba[:3])).max(axis=2) < tol).sum())


def test_scene_render_shows_both_paths_and_names_them(task_and_arrays, tmp_path):
    task, arrays = task_and_arrays
    path = tmp_path / 'scene.png'
    teaching_demo.render_scene(path, task, arrays)
    img = np.asarray(Image.open(path).convert('RGB')).astype(float)
    assert img.shape[1] == 800 and img.std() > 5.0
    for colour in (teaching_demo.DEMO_COLOUR, teaching_demo.EXECUTED_COLOUR):
        assert _pixels_near(img, colour) > 50, colour


def test_teaching_demo_figure_has_curves_and_paths(task_and_arrays, tmp_path):
    task, arrays = task_and_arrays
    status = [IrlStatus(iteration=i, m1=10.0 ** -i, m2=100.0 / i, cost_gap=0.5 / i,
                        step_accepted=i != 3) for i in range(1, 6)]
    path = tmp_path / 'teaching_demo.png'
    plots.plot_teaching_demo(path, task, status, arrays,
                             colours=(teaching_demo.DEMO_COLOUR, teaching_demo.EXECUTED_COLOUR))
    img = np.asarray(Image.open(path).convert('RGB')).astype(float)
    assert img.shape[:2] == (450, 1500)
    assert _pixels_near(img, teaching_demo.EXECUTED_COLOUR) > 50


def test_render_rejects_colours_that_are_not_rgba(task_and_arrays):
    from moirl_ros.core.errors import RenderError
    from moirl_ros.robots import Scene
    from sim_bridge.mujoco_sim import MujocoSim
    task, arrays = task_and_arrays
    sim = MujocoSim(task.robot, Scene(boxes=tuple(task.scene.boxes), goal=task.scene.goal))
    with pytest.raises(RenderError, match='RGBA'):
        sim.image(paths=[arrays['demo_ee']], colours=[(1.0, 0.0, 0.0)], width=64, height=48)


def test_a_colliding_demonstration_is_called_out(task_and_arrays):
    task = task_and_arrays[0]
    demo = task.demonstration()
    assert teaching_demo.demonstration_warning(task, demo) is None
    # Straight through joint space from the start to the demonstration's end: the pillar.
    s = np.linspace(0.0, 1.0, demo.horizon + 1)[:, None]
    q0, q1 = demo.xs[0, :task.nq], demo.xs[-1, :task.nq]
    straight = Trajectory(xs=np.hstack([q0 + s * (q1 - q0), np.zeros((len(s), task.nq))]),
                          us=np.zeros((demo.horizon, task.nq)), dt=demo.dt)
    warning = teaching_demo.demonstration_warning(task, straight)
    assert warning.startswith('WARNING: the demonstration collides with a box in ')
    assert f'in {task.collisions(straight)} knots' in warning and task.collisions(straight) > 0
