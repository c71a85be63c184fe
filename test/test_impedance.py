"""The hand-guiding impedance controller against the real MuJoCo arm (no ROS)."""

import math

from moirl_ros.core.errors import InvalidCommandError, InvalidOptionsError
from moirl_ros.core.impedance import capsule_box_distances, ImpedanceController, ImpedanceGains
from moirl_ros.robots import Box, load_robot, Scene
import numpy as np
import pinocchio as pin
import pytest
from sim_bridge.mujoco_sim import MujocoSim

#: The Kuka task's start (config/kuka.yaml): joint 4 is 0.12 rad from its limit.
KUKA_START = np.array([-0.66, 0.41, 0.0, 1.97, 0.0, -0.78, 0.0])


@pytest.fixture(scope='module')
def robot():
    return load_robot('iiwa14')


def guide(robot, q0, handle, *, seconds, rate_hz=250.0, boxes=(), gains=None):
    """Step MuJoCo with the controller at rate_hz (zero-order hold); record EE and contacts.

    ``handle`` is a (3,) point or a function of time (s) and the start EE position.
    """
    sim = MujocoSim(robot, Scene(boxes=tuple(boxes)), q0=q0)
    ctrl = ImpedanceController(robot, boxes=boxes, posture=q0, gains=gains)
    steps = sim.steps_per_period(1.0 / rate_hz)
    x0 = sim.state().ee_position
    ee, handles, penetration = [], [], 0.0
    for k in range(int(round(seconds * rate_hz))):
        s = sim.state()
        h = handle(k / rate_hz, x0) if callable(handle) else handle
        sim.apply(ctrl.torque(s.q, s.v, h))
        sim.step(steps)
        ee.append(sim.state().ee_position)
        handles.append(np.asarray(h, dtype=float))
        penetration = max(penetration, sim.max_penetration())
    return sim, ctrl, np.array(ee), np.array(handles), penetration


@pytest.mark.parametrize('rate_hz', [1000.0, 250.0])
@pytest.mark.parametrize('q0', [KUKA_START, None], ids=['kuka_start', 'home'])
def test_gravity_compensation_holds_the_arm_for_2_s(robot, q0, rate_hz):
    q0 = robot.q_home if q0 is None else q0
    x0 = MujocoSim(robot, q0=q0).state().ee_position
    sim, ctrl, ee, _, _ = guide(robot, q0, x0, seconds=2.0, rate_hz=rate_hz)
    assert np.linalg.norm(ee - x0, axis=1).max() < 1e-3
    assert np.abs(sim.state().q - q0).max() < 1e-3
    # It holds against gravity: the torque is not zero.
    assert np.abs(ctrl.last.torque).max() > 10.0


@pytest.mark.parametrize('axis', [0, 1, 2])
def test_the_end_effector_follows_a_handle_moved_at_0_3_m_s(robot, axis):
    direction = np.zeros(3)
    direction[axis] = 1.0
    speed, travel = 0.3, 0.15

    def handle(t, x0):
        return x0 + direction * speed * min(t, travel / speed)

    _, _, ee, handles, _ = guide(robot, KUKA_START, handle, seconds=1.5)
    lag = np.linalg.norm(ee - handles, axis=1)
    assert lag.max() < 0.04        # a few cm behind while it moves (critically damped)
    assert lag[-1] < 2e-3          # and there once the handle stops
    # Critically damped: no overshoot beyond the handle along the motion.
    along = (ee - ee[0]) @ direction
    assert along.max() < travel + 2e-3


def test_a_handle_10_cm_away_is_reached_without_jumping(robot):
    x0 = MujocoSim(robot, q0=KUKA_START).state().ee_position
    target = x0 + np.array([0.0, 0.1, 0.0])
    sim = MujocoSim(robot, q0=KUKA_START)
    ctrl = ImpedanceController(robot, posture=KUKA_START)
    speeds, saturated = [], False
    for _ in range(375):
        s = sim.state()
        sim.apply(ctrl.torque(s.q, s.v, target))
        saturated |= ctrl.last.saturated
        sim.step(4)
        speeds.append(np.linalg.norm(sim.state().ee_position - s.ee_position) / 0.004)
    assert np.linalg.norm(sim.state().ee_position - target) < 2e-3
    # Approached at most at max_speed, every torque inside the effort limits.
    assert max(speeds) < 1.05 * ctrl.gains.max_speed
    assert not saturated


def test_the_arm_stops_short_of_a_box_in_the_way(robot):
    x0 = MujocoSim(robot, q0=KUKA_START).state().ee_position
    # A table whose top is 8 cm below the end effector; the handle is 30 cm below.
    table = Box('table', x0 - np.array([0.0, 0.0, 0.18]), np.array([0.15, 0.15, 0.05]))
    sim, ctrl, ee, _, penetration = guide(robot, KUKA_START, x0 - np.array([0.0, 0.0, 0.3]),
                                          seconds=3.0, boxes=(table,))
    assert penetration == 0.0 and not sim.contacts()
    gain = ctrl.gains
    assert 0.0 < ctrl.last.box_distance < gain.box_margin
    # It went down toward the handle and rests in the margin, the spring still pulling down
    # (it may slide slowly along the table: nothing holds it sideways).
    assert x0[2] - ee[-1][2] > 0.02
    assert ctrl.last.spring_force[2] < -5.0
    assert abs(ee[-1][2] - ee[-50][2]) < 1e-3
    assert np.linalg.norm(ee[-1] - ee[-50]) < 5e-3


def test_a_box_moved_into_the_arm_pushes_it_away(robot):
    """A box put within the margin (a page dragging it next to the arm) pushes the arm off."""
    x0 = MujocoSim(robot, q0=KUKA_START).state().ee_position
    near = Box('near', x0 + np.array([0.0, 0.0, -0.04 - 0.05 - 0.05]),
               np.array([0.05, 0.05, 0.05]))
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, KUKA_START)
    _, before = capsule_box_distances(robot, data, (near,))
    assert 0.0 < before < 0.05
    sim, ctrl, _, _, penetration = guide(robot, KUKA_START, x0, seconds=1.0, boxes=(near,))
    assert penetration == 0.0
    assert ctrl.last.box_distance > before


def test_near_a_joint_limit_the_joint_is_pushed_back(robot):
    q0 = KUKA_START.copy()
    upper = robot.model.upperPositionLimit[3]
    q0[3] = upper - 0.03                 # the elbow 0.03 rad from its limit
    x0 = MujocoSim(robot, q0=q0).state().ee_position
    sim, ctrl, _, _, _ = guide(robot, q0, x0, seconds=2.0)
    margin = ctrl.gains.limit_margin
    assert sim.state().q[3] < upper - 0.9 * margin
    # And a handle pulling the elbow straighter still does not take it into the limit.
    q1 = KUKA_START.copy()
    q1[3] = upper - 0.12
    sim = MujocoSim(robot, q0=q1)
    ctrl = ImpedanceController(robot, posture=q1)
    x1 = sim.state().ee_position
    shoulder = sim.data.xpos[2].copy()
    toward = (shoulder - x1) / np.linalg.norm(shoulder - x1)  # folding the elbow closes q4
    worst = -math.inf
    for _ in range(500):
        s = sim.state()
        sim.apply(ctrl.torque(s.q, s.v, x1 + 0.3 * toward))
        sim.step(4)
        worst = max(worst, sim.state().q[3])
    assert worst < upper - 0.01


def test_torques_stay_within_the_effort_limits(robot):
    ctrl = ImpedanceController(robot, gains=ImpedanceGains(
        max_force=1e4, stiffness=1e5, max_speed=100.0, max_frequency=100.0))
    tau = ctrl.torque(KUKA_START, np.full(7, 3.0), np.array([2.0, 2.0, 2.0]))
    assert np.all(np.abs(tau) <= robot.model.effortLimit + 1e-12)
    assert ctrl.last.saturated


@pytest.mark.parametrize('name, value, words', [
    ('stiffness', 0.0, 'stiffness must be a finite number > 0, got 0.0'),
    ('stiffness', math.inf, 'stiffness must be a finite number > 0, got inf'),
    ('damping_ratio', -1.0, 'damping_ratio must be a finite number > 0'),
    ('max_force', math.nan, 'max_force must be a finite number > 0, got nan'),
    ('max_frequency', 0.0, 'max_frequency must be a finite number > 0, got 0.0'),
    ('max_speed', -0.1, 'max_speed must be a finite number > 0, got -0.1'),
    ('joint_damping', -0.5, 'joint_damping must be a finite number >= 0, got -0.5'),
    ('posture_frequency', -1.0, 'posture_frequency must be a finite number >= 0'),
    ('limit_margin', 0.0, 'limit_margin must be a finite number > 0'),
    ('limit_frequency', -2.0, 'limit_frequency must be a finite number >= 0'),
    ('box_margin', -0.01, 'box_margin must be a finite number > 0'),
    ('box_stiffness', 'a lot', "box_stiffness must be a finite number >= 0, got 'a lot'"),
    ('stiffness', True, 'stiffness must be a finite number > 0, got True'),
])
def test_bad_gains_are_rejected_naming_the_gain(name, value, words):
    with pytest.raises(InvalidOptionsError, match=words.replace('(', r'\(')) as info:
        ImpedanceGains(**{name: value})
    assert info.value.option == name


def test_a_limit_margin_wider_than_half_a_joint_range_is_rejected(robot):
    with pytest.raises(InvalidOptionsError, match='limit_margin must be less than half the '
                       'smallest joint range of iiwa14'):
        ImpedanceController(robot, gains=ImpedanceGains(limit_margin=2.5))


def test_bad_states_and_handles_are_rejected_naming_them(robot):
    ctrl = ImpedanceController(robot)
    q, v = robot.q_home, np.zeros(7)
    with pytest.raises(InvalidCommandError, match='handle must be 3 finite numbers'):
        ctrl.torque(q, v, [0.5, math.nan, 0.5])
    with pytest.raises(InvalidCommandError, match='handle must be 3 finite numbers'):
        ctrl.torque(q, v, [0.5, 0.5])
    with pytest.raises(InvalidCommandError, match=r'q has 6 values, expected 7'):
        ctrl.torque(q[:6], v, [0.5, 0.0, 0.5])
    bad = v.copy()
    bad[2] = math.inf
    with pytest.raises(InvalidCommandError, match=r'v\[2\] \(iiwa_joint_3\) is inf'):
        ctrl.torque(q, bad, [0.5, 0.0, 0.5])
    with pytest.raises(InvalidCommandError, match='posture has 3 values'):
        ctrl.set_posture([0.0, 0.0, 0.0])


def test_capsule_box_distances_agree_with_the_scene_checks(robot):
    from moirl_ros.core.tasks.kuka import _capsule_box_distances
    boxes = (Box('a', np.array([0.5, 0.0, 0.3]), np.array([0.06, 0.06, 0.25])),
             Box('b', np.array([0.45, 0.0, 0.85]), np.array([0.15, 0.2, 0.03])))
    data = robot.model.createData()
    rng = np.random.default_rng(3)
    moving = [c for c in robot.capsules if c.parent_joint != 0]
    for _ in range(30):
        q = KUKA_START + rng.normal(0.0, 0.6, 7)
        pin.forwardKinematics(robot.model, data, q)
        pairs, closest = capsule_box_distances(robot, data, boxes)
        reference = _capsule_box_distances(robot, data, boxes, moving)
        assert closest == pytest.approx(reference.min(), abs=1e-12)
        assert len(pairs) == reference.size
        # Only the pairs near enough are computed; the bound never hides a closer one.
        near, bound = capsule_box_distances(robot, data, boxes, within=0.05)
        assert {(i, j) for i, j, d, _, _ in pairs if d < 0.05} <= {(i, j) for i, j, *_ in near}
        assert bound <= closest + 1e-12


@pytest.mark.parametrize('rate_hz', [250.0, 125.0])
def test_a_control_period_of_delay_keeps_it_stable(robot, rate_hz):
    """Each torque acts one period late (a node answering a state while the next is due)."""
    sim = MujocoSim(robot, q0=KUKA_START)
    ctrl = ImpedanceController(robot, posture=KUKA_START)
    target = sim.state().ee_position + np.array([0.0, 0.1, 0.0])
    steps = sim.steps_per_period(1.0 / rate_hz)
    pending = None
    errors = []
    for _ in range(int(3.0 * rate_hz)):
        s = sim.state()
        tau = ctrl.torque(s.q, s.v, target)
        if pending is not None:
            sim.apply(pending)
        pending = tau
        sim.step(steps)
        errors.append(np.linalg.norm(sim.state().ee_position - target))
    # At the handle for the last second; the arm's null space (the wrist) settles slowly on
    # the weak posture, without growing.
    assert max(errors[-int(rate_hz):]) < 2e-3
    assert np.abs(sim.state().v).max() < 0.1


def test_a_slow_loop_softens_instead_of_oscillating_when_its_period_is_given(robot):
    """At 25 Hz with a period of delay the 5 Hz spring oscillates; told the period, it holds.

    The controller lowers its frequencies and still brings the arm to the handle, slower.
    """
    results = {}
    for told in (False, True):
        sim = MujocoSim(robot, q0=KUKA_START)
        ctrl = ImpedanceController(robot, posture=KUKA_START)
        target = sim.state().ee_position + np.array([0.0, 0.1, 0.0])
        pending = None
        errors = []
        for _ in range(125):                      # 5 s at 25 Hz
            s = sim.state()
            tau = ctrl.torque(s.q, s.v, target, period=0.04 if told else None)
            if pending is not None:
                sim.apply(pending)
            pending = tau
            sim.step(40)
            errors.append(np.linalg.norm(sim.state().ee_position - target))
        results[told] = errors
    assert max(results[False][-25:]) > 0.05
    assert max(results[True][-25:]) < 0.02
    assert max(results[True][-10:]) <= max(results[True][-25:-15]) + 1e-4   # still closing
