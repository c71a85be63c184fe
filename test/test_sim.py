"""MujocoSim without ROS: gravity hold, command validation, contacts, pictures, scene files."""

import math
import sys

from moirl_ros.conversions import scene_from_msg, scene_to_msg, scenes_equal, SceneSpec
from moirl_ros.core.errors import InvalidCommandError, InvalidOptionsError, InvalidSceneError
from moirl_ros.robots import Box, Scene
import numpy as np
import pytest
from sim_bridge.mujoco_sim import MujocoSim
from sim_bridge.scene import load_scene

#: A box in front of the arm at home: bending joint 2 forward drives links 3-4 into it.
BOX = Box('front', np.array([0.55, 0.0, 0.45]), np.array([0.1, 0.15, 0.1]))
GOAL = np.array([0.5, 0.3, 0.5])


@pytest.fixture(scope='module')
def sim_factory():
    def make(**kwargs):
        return MujocoSim('iiwa14', Scene(boxes=(BOX,), goal=GOAL), **kwargs)
    return make


def test_gravity_hold_keeps_the_arm_still_for_2_s(sim_factory):
    sim = sim_factory()
    q0 = sim.state().q
    sim.step(2000)
    state = sim.state()
    assert state.time == pytest.approx(2.0)
    assert np.abs(state.q - q0).max() < 1e-4
    assert np.abs(state.v).max() < 1e-3
    # It holds against gravity, so the applied torque is not zero.
    assert np.abs(state.tau).max() > 1.0


def test_hold_recovers_from_a_push_to_the_held_position(sim_factory):
    sim = sim_factory()
    q0 = sim.state().q
    sim.data.qvel[:] = 0.3  # a push: every joint moving at 0.3 rad/s
    sim.step(2000)
    assert np.abs(sim.state().q - q0).max() < 5e-3


def test_torque_of_wrong_length_or_nan_raises_naming_it(sim_factory):
    sim = sim_factory()
    good = sim.state().tau
    sim.apply(good)
    with pytest.raises(InvalidCommandError, match=r'has 6 values, expected 7'):
        sim.apply(np.zeros(6))
    bad = good.copy()
    bad[3] = math.nan
    with pytest.raises(InvalidCommandError, match=r'torque\[3\] \(iiwa_joint_4\) is nan'):
        sim.apply(bad)
    bad[3] = math.inf
    with pytest.raises(InvalidCommandError, match=r'iiwa_joint_4'):
        sim.apply(bad)
    with pytest.raises(InvalidCommandError, match='not numeric'):
        sim.apply(['a'] * 7)
    # The last good torque stays in force.
    assert np.array_equal(sim.data.ctrl, good)


def test_torques_beyond_the_effort_limits_are_clamped(sim_factory):
    sim = sim_factory()
    sim.apply(np.full(7, 1e4))
    sim.step(1)
    assert np.allclose(sim.state().tau, sim.effort_limits)


def test_no_collision_at_start_and_collision_when_driven_into_the_box(sim_factory):
    sim = sim_factory()
    assert not sim.in_collision()
    assert sim.max_penetration() == 0.0
    target = sim.state().q
    target[1] += 0.6  # lean forward into the box
    sim.hold(target)
    sim.step(1500)
    contacts = sim.contacts()
    assert sim.in_collision()
    assert {c.obstacle for c in contacts} == {'front'}
    assert all(c.robot_geom.startswith('iiwa_link_') for c in contacts)
    assert sim.max_penetration() > 0.0


def test_control_period_must_be_a_multiple_of_the_timestep(sim_factory):
    sim = sim_factory()
    assert sim.steps_per_period(0.01) == 10
    assert sim.steps_per_period(0.001) == 1
    with pytest.raises(InvalidOptionsError, match='whole multiple'):
        sim.steps_per_period(0.0025)
    with pytest.raises(InvalidOptionsError):
        sim.steps_per_period(0.0)
    with pytest.raises(InvalidOptionsError):
        MujocoSim('iiwa14', timestep=-1.0)


def test_bad_start_configuration_is_rejected():
    with pytest.raises(InvalidSceneError, match='start configuration has 3 values'):
        MujocoSim('iiwa14', q0=[0.0, 0.0, 0.0])
    with pytest.raises(InvalidSceneError, match=r'start configuration is outside the joint '
                       r'limits: iiwa_joint_1 100 rad not in \[-2\.967, 2\.967\]'):
        MujocoSim('iiwa14', q0=[100.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])


def test_render_writes_a_png_of_the_scene_with_paths(sim_factory, tmp_path):
    sim = sim_factory()
    path = tmp_path / 'scene.png'
    line = np.linspace(sim.state().ee_position, GOAL, 40)
    out = sim.render(path, width=320, height=240, paths={'plan': line, 'run': line + 0.05})
    assert out == str(path)
    data = path.read_bytes()
    assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 1000
    from PIL import Image
    img = np.asarray(Image.open(path))
    assert img.shape == (240, 320, 3)
    assert img.std() > 5.0  # not a blank frame


def test_scene_file_round_trips_through_the_message(tmp_path):
    path = tmp_path / 'scene.yaml'
    path.write_text(
        'name: test_scene\n'
        'goal: [0.5, 0.3, 0.5]\n'
        'start: [0.1, 0.5, 0.0, -1.0, 0.0, 0.8, 0.0]\n'
        'expert_weights: {running: {goal: 1.0}}\n'
        'boxes:\n'
        '  - {name: a, position: [0.5, -0.3, 0.3], size: [0.2, 0.2, 0.6]}\n'
        '  - {name: b, position: [0.4, 0.4, 0.2], half_extents: [0.1, 0.1, 0.1],\n'
        '     rpy: [0.0, 0.0, 0.5]}\n'
        '  - name: c\n'
        '    pose: {position: [0.3, 0.0, 1.2], quaternion: [0.0, 0.0, 0.0, 2.0]}\n'
        '    size: [0.1, 0.1, 0.1]\n')
    scene, ignored = load_scene(path)
    assert ignored == ['expert_weights']
    assert scene.name == 'test_scene' and scene.robot_name == 'iiwa14'
    assert [b.name for b in scene.boxes] == ['a', 'b', 'c']
    assert np.allclose(scene.boxes[0].half_extents, [0.1, 0.1, 0.3])
    assert np.allclose(scene.boxes[2].rotation, np.diag([-1.0, -1.0, 1.0]))
    back = scene_from_msg(scene_to_msg(scene))
    assert scenes_equal(scene, back)
    assert back.joint_names == scene.joint_names
    sim = MujocoSim(scene.robot_name, scene.geometry, q0=scene.start)
    assert np.allclose(sim.state().q, scene.start)


def test_scene_without_goal_round_trips():
    scene = SceneSpec(name='empty', joint_names=('a',), start=[0.5])
    back = scene_from_msg(scene_to_msg(scene))
    assert back.goal is None and scenes_equal(scene, back)


@pytest.mark.parametrize('text, match', [
    ('boxes: [{position: [0, 0, 1]}]\n', 'no size'),
    ('boxes: [{position: [0, 0, 1], size: [0.1, -0.1, 0.1]}]\n',
     r'size must be 3 positive numbers, got \[0.1, -0.1, 0.1\]'),
    ('boxes: [{position: [0, 0], size: [0.1, 0.1, 0.1]}]\n', 'position must be 3'),
    ('boxes: [{position: [0, 0, 1], size: [1, 1, 1], colour: red}]\n', 'unknown keys'),
    ('start: [0, 0]\n', 'start configuration'),
    ('goal: [0, .nan, 1]\n', 'goal must be 3 finite'),
    ('robot: r2d2\n', 'unknown robot'),
    ('[1, 2]\n', 'must be a mapping'),
])
def test_malformed_scene_files_are_rejected_naming_the_field(tmp_path, text, match):
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    with pytest.raises(InvalidSceneError, match=match):
        load_scene(path)


def test_the_sim_module_never_imports_rclpy():
    import subprocess
    code = ('import sys, sim_bridge.mujoco_sim; '
            'sys.exit(1 if "rclpy" in sys.modules else 0)')
    assert subprocess.run([sys.executable, '-c', code]).returncode == 0


def test_the_kuka_task_file_is_a_sim_scene_file_and_both_readers_agree():
    kuka = pytest.importorskip('moirl_ros.core.tasks.kuka')
    import os
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        'config', 'kuka.yaml')
    if not os.path.exists(path):
        pytest.skip('config/kuka.yaml not written yet')
    ours, ignored = load_scene(path)
    assert {'expert_weights'} <= set(ignored)
    theirs = scene_from_msg(scene_to_msg(kuka.scene_from_yaml(path)))
    assert scenes_equal(ours, theirs)
    sim = MujocoSim(ours.robot_name, ours.geometry, q0=ours.start)
    assert not sim.in_collision()


def test_set_scene_moves_boxes_in_place_and_rebuilds_for_a_new_box_set(sim_factory):
    sim = sim_factory()
    target = sim.state().q
    target[1] += 0.6                  # leaning forward drives links 3-4 into BOX
    sim.hold(target)
    sim.step(300)
    q, v, t = sim.state().q, sim.state().v, sim.time
    assert np.abs(v).max() > 0.01     # moving: the state must carry over as it is
    # The box moved out of the way (same name and size): moved in place, not rebuilt.
    moved = Box('front', np.array([0.55, 0.8, 0.45]), BOX.half_extents)
    assert sim.set_scene(Scene(boxes=(moved,), goal=GOAL + 0.1)) is False
    assert np.array_equal(sim.state().q, q) and np.array_equal(sim.state().v, v)
    assert sim.holding and np.allclose(sim.goal, GOAL + 0.1)
    sim.step(1200)
    assert not sim.in_collision()
    # A resized box, and a second one: rebuilt, with q, v, time and the hold carried over.
    q, v, t = sim.state().q, sim.state().v, sim.time
    grown = Box('front', np.array([0.55, 0.0, 0.45]), np.array([0.1, 0.15, 0.1]))
    extra = Box('extra', np.array([-0.5, 0.0, 0.3]), np.array([0.05, 0.05, 0.05]))
    assert sim.set_scene(Scene(boxes=(grown, extra), goal=GOAL)) is True
    assert np.array_equal(sim.state().q, q) and np.array_equal(sim.state().v, v)
    assert sim.time == t and sim.holding
    sim.step(200)
    assert {c.obstacle for c in sim.contacts()} == {'front'}   # the rebuilt model collides
    # Boxes removed: the bare robot, nothing to collide with.
    assert sim.set_scene(None) is True
    sim.step(10)
    assert not sim.in_collision() and sim.goal is None


def test_set_scene_refuses_duplicate_box_names_and_keeps_the_scene(sim_factory):
    sim = sim_factory()
    with pytest.raises(InvalidSceneError, match="duplicate obstacle name 'a'"):
        sim.set_scene(Scene(boxes=(Box('a', np.zeros(3) + 1.0, np.full(3, 0.1)),
                                   Box('a', np.zeros(3) - 1.0, np.full(3, 0.1)))))
    assert [b.name for b in sim.scene.boxes] == ['front']


def test_a_torque_command_survives_a_rebuild(sim_factory):
    """In torque mode the command in force stays in force across a rebuilt model."""
    a = sim_factory()
    b = sim_factory()
    tau = a.state().tau + np.linspace(-1.0, 1.0, 7)
    for sim in (a, b):
        sim.apply(tau)
        sim.step(100)
    b.set_scene(Scene(boxes=(BOX, Box('far', np.array([-1.0, -1.0, 0.2]), np.full(3, 0.1))),
                      goal=GOAL))
    for sim in (a, b):
        sim.step(100)
    assert not b.holding
    np.testing.assert_allclose(b.state().q, a.state().q, atol=1e-9)
