"""The Kuka reach task: features, demonstrations that reach without collision, bad input."""

import dataclasses
import os
import types

from moirl_ros.core import residuals
from moirl_ros.core.demo import Trajectory
from moirl_ros.core.errors import (InvalidDemonstrationError, InvalidOptionsError,
                                   InvalidSceneError)
from moirl_ros.core.tasks import get_task
from moirl_ros.core.tasks import kuka
from moirl_ros.robots import Scene
import mujoco
import numpy as np
import pinocchio as pin
import pytest

CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config')


@pytest.fixture(scope='module', params=['kuka', 'kuka_changed'])
def task(request):
    return get_task(request.param)


@pytest.fixture(scope='module')
def demo(task):
    return task.demonstration()


def test_features_as_in_the_paper(task):
    paper = get_task(task.name, obstacle_features='per_pair')
    ocp = paper.make_ocp()
    assert (ocp.n_running, ocp.n_features) == (19, 37)
    assert ocp.feature_names == paper.feature_names
    run = [n for n in ocp.feature_names if n.startswith('running/')]
    term = [n for n in ocp.feature_names if n.startswith('terminal/')]
    assert run[:3] == ['running/goal', 'running/xreg', 'running/ureg']
    assert term[:2] == ['terminal/goal', 'terminal/xreg'] and len(term) == 18
    assert sum(n.startswith('running/obstacle_') for n in run) == 16
    links = {n.split('/')[1].rsplit('_', 1)[0] for n in run[3:]}
    assert links == {f'obstacle_iiwa_link_{i}' for i in (4, 5, 6, 7)}
    assert np.all((paper.expert_weights >= 0) & (paper.expert_weights <= 1))  # paper's bounds
    np.testing.assert_allclose(ocp.weights, 1.0)  # neutral, not the expert's


LINKS = [f'obstacle_iiwa_link_{i}' for i in (4, 5, 6, 7)]


def test_default_features_are_one_per_link_in_every_scene(task, demo):
    ocp = task.make_ocp()
    assert task.obstacle_features == 'per_link'
    assert ocp.feature_names == tuple(
        [f'running/{n}' for n in ['goal', 'xreg', 'ureg'] + LINKS]
        + [f'terminal/{n}' for n in ['goal', 'xreg'] + LINKS])
    # Each link's feature is the sum of its per-pair features; the expert's cost is the same.
    paper = get_task(task.name, obstacle_features='per_pair')
    paper_ocp = paper.make_ocp()
    phi, phi_pairs = ocp.features(demo), paper_ocp.features(demo)
    for phase in ('running', 'terminal'):
        for link in LINKS:
            pairs = [i for i, n in enumerate(paper_ocp.feature_names)
                     if n.startswith(f'{phase}/{link}_')]
            assert len(pairs) == 4
            i = ocp.feature_names.index(f'{phase}/{link}')
            assert phi[i] == pytest.approx(phi_pairs[pairs].sum(), rel=1e-12, abs=1e-15)
    assert ocp.cost(demo, task.expert_weights) == pytest.approx(
        paper_ocp.cost(demo, paper.expert_weights), rel=1e-12)
    np.testing.assert_allclose(paper.demonstration().xs, demo.xs, atol=1e-9)


def test_per_link_features_have_the_same_names_with_other_boxes():
    base = kuka.SCENES['kuka']
    names = get_task('kuka').feature_names
    moved = dict(base, boxes=[dict(b, position=[p + 0.03 for p in b['position']])
                              for b in base['boxes']])
    fewer = dict(base, boxes=base['boxes'][:2])
    more = dict(base, boxes=base['boxes'] + [
        {'name': 'extra', 'position': [0.3, -0.5, 0.3], 'size': [0.1, 0.1, 0.1]}])
    none = dict(base, boxes=[], goal=[0.45, 0.3, 0.5])
    for scene in (moved, fewer, more, none, kuka.SCENES['kuka_changed']):
        assert get_task('kuka', scene=scene).feature_names == names
    # Without boxes the obstacle features are zero.
    empty = get_task('kuka', scene=none)
    demo = empty.demonstration()
    phi = empty.make_ocp().features(demo)
    assert all(phi[i] == 0 for i, n in enumerate(names) if 'obstacle_' in n)
    assert empty.success(demo)


def test_obstacle_features_option_is_checked():
    with pytest.raises(InvalidOptionsError, match='obstacle_features must be one of'):
        get_task('kuka', obstacle_features='per_box')
    with pytest.raises(InvalidSceneError, match='obstacle_features must be one of'):
        get_task('kuka', scene=dict(kuka.SCENES['kuka'], obstacle_features='pairs'))
    scene = kuka.builtin_scene('kuka')
    with pytest.raises(InvalidOptionsError, match='expert weights of its'):
        get_task('kuka', scene=scene, obstacle_features='per_pair')
    paper = get_task('kuka', scene=scene.without_expert(), obstacle_features='per_pair')
    assert len(paper.feature_names) == 37
    again = kuka.scene_from_dict(kuka.scene_to_dict(paper.scene))
    assert again.obstacle_features == 'per_pair'


def test_per_link_obstacle_gradient_matches_finite_differences():
    """The summed feature's derivatives through the action model, against central differences."""
    import crocoddyl
    task = get_task('kuka')
    ocp = task.make_ocp()
    run = ocp.problem.runningModels[0]
    data = run.createData()
    w = np.zeros(ocp.n_features)
    for i, n in enumerate(ocp.feature_names):
        w[i] = 1.0 if n.startswith('running/obstacle_') else 0.0
    ocp.set_weights(w)
    # A configuration near the pillar: several boxes inside the margin of several links.
    demo = task.demonstration()
    phi = ocp.knot_features(demo)[0]
    k = int(np.argmax(phi[:, 3:7].sum(axis=1)))
    assert phi[k, 3:7].sum() > 0
    x, u = demo.xs[k].copy(), demo.us[k].copy()
    x[:7] += 0.01   # closer, off the trajectory's own knot
    run.calc(data, x, u)
    run.calcDiff(data, x, u)
    grad = np.array(data.Lx)
    assert np.abs(grad).max() > 0
    eps = 1e-6
    fd = np.zeros(14)
    for j in range(14):
        for s in (1, -1):
            xp = x.copy()
            xp[j] += s * eps
            run.calc(data, xp, u)
            fd[j] += s * data.cost / (2 * eps)
    np.testing.assert_allclose(grad, fd, rtol=1e-4, atol=1e-7 * np.abs(fd).max())
    del crocoddyl


def test_demonstration_reaches_without_collision(task, demo):
    assert demo.xs.shape == (101, 14) and demo.us.shape == (100, 7)
    np.testing.assert_allclose(demo.xs[0], task.x0)
    assert task.goal_distance(demo) < task.goal_tolerance == 0.02
    assert task.collisions(demo) == 0
    assert task.limit_violation(demo) == 0
    assert task.success(demo)
    # Some obstacle feature is active: the obstacles shape the demonstration.
    ocp = task.make_ocp()
    phi = ocp.features(demo)
    obstacle = [i for i, n in enumerate(ocp.feature_names) if 'obstacle_' in n]
    assert phi[obstacle].max() > 0
    # The problem's cost is w* . Phi plus the joint-limit penalty, which the demonstration
    # touches at most (kuka_changed presses on the bound JOINT_LIMIT_MARGIN inside a limit).
    w_phi = task.expert_weights @ phi
    assert (1 - 1e-12) * w_phi <= ocp.cost(demo, task.expert_weights) <= (1 + 1e-3) * w_phi
    bare = get_task(task.name, joint_limits=None).make_ocp()
    assert bare.cost(demo, task.expert_weights) == pytest.approx(w_phi, rel=1e-9)


def _perturbed_expert(name: str, joint_limits):
    """Return the first of bench_kuka_learn's perturbed experts (rng seed 1).

    A weighting whose optimum without limits leaves one by 0.25 rad.
    """
    scene = kuka.builtin_scene(name)
    rng = np.random.default_rng(1)
    ew = {k: v * float(np.exp(rng.uniform(-np.log(3), np.log(3))))
          for k, v in scene.expert_weights.items()}
    return kuka.KukaTask(dataclasses.replace(scene, expert_weights=ew), name=name,
                         joint_limits=joint_limits)


def test_joint_limits_hold_where_the_unlimited_optimum_leaves_them():
    free = _perturbed_expert('kuka', None).demonstration()
    task = _perturbed_expert('kuka', kuka.JOINT_LIMIT_SCALE)
    assert task.limit_violation(free) > 0.2
    assert not task.success(free)
    demo = task.demonstration()
    # The limited problem takes another path, clear of the bound JOINT_LIMIT_MARGIN inside
    # each limit (a soft penalty would let a little through where it binds).
    assert task.limit_violation(demo) == 0
    q = demo.xs[:, :task.nq]
    m = task.model
    inner = np.maximum(q - (m.upperPositionLimit - kuka.JOINT_LIMIT_MARGIN),
                       (m.lowerPositionLimit + kuka.JOINT_LIMIT_MARGIN) - q)
    assert inner.max() < 0
    assert task.success(demo)


def test_joint_limit_penalty_bounds_positions_inside_and_velocities_at_the_limits(task, demo):
    """The penalty adds scale max(w) dt 0.5 excess^2 per running knot.

    From the bound JOINT_LIMIT_MARGIN inside a position limit, from the limit itself for a
    velocity.
    """
    ocp = task.make_ocp()
    w = task.expert_weights
    m = task.model
    scale = kuka.JOINT_LIMIT_SCALE * w.max()
    base = ocp.cost(demo, w)
    xs = np.array(demo.xs)
    xs[30, 3] = m.upperPositionLimit[3] - kuka.JOINT_LIMIT_MARGIN + 0.01     # 0.01 past
    xs[50, task.nq + 0] = 1.5 * m.velocityLimit[0]                          # 0.5 vlim past
    bent = Trajectory(xs=xs, us=demo.us, dt=demo.dt)
    added = ocp.cost(bent, w) - w @ ocp.features(bent)
    expect = scale * demo.dt * 0.5 * (0.01 ** 2 + (0.5 * m.velocityLimit[0]) ** 2)
    assert added - (base - w @ ocp.features(demo)) == pytest.approx(expect, rel=1e-6)


def test_joint_limit_penalty_keeps_the_scale_invariance(task, demo):
    """The penalty's weight is scale * max(w): c w has the solution of w."""
    ocp = task.make_ocp()
    w = task.expert_weights
    ocp.reset_warm_start()
    a = ocp.solve(w, tol=1e-10, max_iter=300)
    ocp.reset_warm_start()
    b = ocp.solve(7.0 * w, tol=7e-10, max_iter=300)
    np.testing.assert_allclose(a.trajectory.xs, b.trajectory.xs, atol=1e-6)
    assert b.cost == pytest.approx(7.0 * a.cost, rel=1e-6)


def test_bad_joint_limit_scale_is_rejected():
    for bad in (0.0, -1.0, float('nan'), float('inf')):
        with pytest.raises(ValueError, match='joint_limits must be > 0 or None'):
            get_task('kuka', joint_limits=bad)


def test_an_option_a_task_does_not_take_is_named():
    with pytest.raises(InvalidOptionsError,
                       match="task 'pm1' takes no option joint_limits; it takes scene"):
        get_task('pm1', joint_limits=None)
    with pytest.raises(InvalidOptionsError, match="task 'kuka' takes no option radius; it "
                       'takes scene, residual, joint_limits'):
        get_task('kuka', radius=1.0)


def test_demonstration_has_no_mujoco_contact(task, demo):
    """The same trajectory in the MuJoCo scene of the task touches nothing."""
    robot = task.robot
    m = mujoco.MjModel.from_xml_string(
        robot.mjcf(Scene(boxes=task.scene.boxes, goal=task.scene.goal)))
    d = mujoco.MjData(m)
    for x in demo.xs[::5]:
        d.qpos[:] = x[:7]
        mujoco.mj_forward(m, d)
        assert d.ncon == 0


def test_collisions_agree_with_mujoco():
    """Sweeping joint 1 at the start posture drives the wrist through the pillar.

    The task's count and MuJoCo's contacts agree knot by knot.
    """
    task = get_task('kuka')
    q = np.tile(task.scene.start, (101, 1))
    q[:, 0] = np.linspace(task.scene.start[0], -task.scene.start[0], 101)
    sweep = Trajectory(xs=np.hstack([q, np.zeros_like(q)]), us=np.zeros((100, 7)), dt=0.01)
    hits = (task.clearance(sweep) < 0).any(axis=(1, 2))
    assert task.collisions(sweep) == hits.sum() > 5
    m = mujoco.MjModel.from_xml_string(task.robot.mjcf(Scene(boxes=task.scene.boxes)))
    d = mujoco.MjData(m)
    contact = []
    for qk in q:
        d.qpos[:] = qk
        mujoco.mj_forward(m, d)
        contact.append(any(c.dist < 0 for c in d.contact[:d.ncon]))
    assert np.array_equal(np.array(contact), hits)


def test_start_in_collision_is_rejected():
    task = get_task('kuka')
    data = task.model.createData()
    pin.framesForwardKinematics(task.model, data, task.scene.start)
    ee = data.oMf[task.robot.ee_frame_id].translation
    boxes = (dataclasses.replace(task.scene.boxes[0], position=ee.copy()),) + \
        task.scene.boxes[1:]
    with pytest.raises(InvalidSceneError,
                       match=r"start configuration collides: iiwa_link_\d with obstacle 'pillar'"):
        kuka.check_scene(dataclasses.replace(task.scene, boxes=boxes))


@pytest.mark.skipif(not residuals.native_available(), reason='extension not built')
def test_native_and_python_residuals_give_the_same_features(task, demo):
    phi_c = get_task(task.name, residual='native').make_ocp().features(demo)
    phi_p = get_task(task.name, residual='python').make_ocp().features(demo)
    np.testing.assert_allclose(phi_c, phi_p, rtol=1e-10, atol=1e-14)


def test_scene_files_match_builtins():
    for name in ('kuka', 'kuka_changed'):
        a = kuka.scene_from_yaml(os.path.join(CONFIG, f'{name}.yaml'))
        b = kuka.builtin_scene(name)
        assert a.expert_weights == b.expert_weights
        np.testing.assert_allclose(a.start, b.start)
        np.testing.assert_allclose(a.goal, b.goal)
        assert [x.name for x in a.boxes] == [x.name for x in b.boxes]
        c = kuka.scene_from_dict(kuka.scene_to_dict(b))
        np.testing.assert_allclose([x.half_extents for x in c.boxes],
                                   [x.half_extents for x in b.boxes])


def _scene_dict(**changes):
    data = dict(kuka.SCENES['kuka'])
    data.update(changes)
    return data


def test_obstacle_inside_the_base_is_rejected():
    boxes = list(kuka.SCENES['kuka']['boxes'])
    boxes[2] = {'name': 'crate', 'position': [0.05, 0.0, 0.1], 'size': [0.1, 0.1, 0.1]}
    with pytest.raises(InvalidSceneError, match="obstacle 'crate'.*inside the robot base"):
        get_task('kuka', scene=_scene_dict(boxes=boxes))


def test_goal_out_of_reach_is_rejected():
    with pytest.raises(InvalidSceneError, match='goal .* out of reach.*reaches 0.946 m'):
        get_task('kuka', scene=_scene_dict(goal=[1.5, 0.0, 0.4]))
    with pytest.raises(InvalidSceneError, match='below the floor'):
        get_task('kuka', scene=_scene_dict(goal=[0.5, 0.0, -0.1]))


def test_malformed_scenes_are_rejected():
    with pytest.raises(InvalidSceneError, match='start configuration'):
        get_task('kuka', scene=_scene_dict(start=[0.0] * 6))
    with pytest.raises(InvalidSceneError, match='unknown robot'):
        get_task('kuka', scene=_scene_dict(robot='r2d2'))
    with pytest.raises(InvalidSceneError, match='unknown scene keys'):
        get_task('kuka', scene=_scene_dict(colour='red'))
    with pytest.raises(InvalidSceneError, match='outside the joint limits'):
        get_task('kuka', scene=_scene_dict(start=[0.0, 2.5, 0, 1.0, 0, 0, 0]))
    with pytest.raises(InvalidSceneError, match=r'horizon must be an integer in \[2, 10000\], '
                       r'got 100000000 \(a problem takes about 0.34 MB a knot\)'):
        get_task('kuka', scene=_scene_dict(horizon=100_000_000))   # before any allocation
    boxes = list(kuka.SCENES['kuka']['boxes'])
    boxes[0] = dict(boxes[0], size=[0.12, -0.12, 0.5])
    with pytest.raises(InvalidSceneError, match=r"box 0 \('pillar'\): size must be 3 positive "
                       r'numbers, got \[0.12, -0.12, 0.5\]'):
        get_task('kuka', scene=_scene_dict(boxes=boxes))


def test_a_scene_file_that_is_not_text_is_named(tmp_path):
    path = tmp_path / 'binary.yaml'
    path.write_bytes(b'\xff\xfe\x00garbage')
    with pytest.raises(InvalidSceneError, match=f'cannot read scene {path}: not UTF-8 text '
                       r'\(byte 0\); a scene is a YAML file'):
        get_task('kuka', scene=str(path))


def test_scene_with_joints_out_of_the_robots_order_is_rejected(task):
    """A scene naming the joints in another order than the robot's is refused, not misread.

    A scene message's start (and its demonstrations) are read in the robot's joint order.
    """
    names = task.robot.joint_names
    spec = types.SimpleNamespace(name='shuffled', robot_name='iiwa14', boxes=task.scene.boxes,
                                 goal=task.scene.goal, start=task.scene.start,
                                 joint_names=names[1:] + names[:1])
    with pytest.raises(InvalidSceneError, match=r"scene 'shuffled': joint names "
                       r"\['iiwa_joint_2', .* not those of robot 'iiwa14' in its order"):
        get_task('kuka', scene=spec)
    get_task('kuka', scene=types.SimpleNamespace(**{**vars(spec), 'joint_names': names}))
    get_task('kuka', scene=types.SimpleNamespace(**{**vars(spec), 'joint_names': ()}))


def test_demonstration_with_wrong_joint_count_is_rejected(task):
    six = Trajectory(xs=np.zeros((101, 12)), us=np.zeros((100, 6)), dt=0.01)
    with pytest.raises(InvalidDemonstrationError, match='6 joints.*has 7 joints'):
        task.check_demonstration(six)
    with pytest.raises(InvalidDemonstrationError):
        task.make_ocp().features(six)


def test_demonstration_beyond_the_joint_limits_is_rejected(task, demo):
    """Within DEMO_LIMIT_TOLERANCE of a limit is accepted (encoder noise).

    Beyond it the first such knot and its joint are named.
    """
    hi = task.model.upperPositionLimit[3]
    xs = np.array(demo.xs)
    xs[40:, 3] = hi + 0.5 * kuka.DEMO_LIMIT_TOLERANCE
    assert task.check_demonstration(Trajectory(xs=xs, us=demo.us, dt=demo.dt))
    xs[60:, 3] = 1e6
    with pytest.raises(InvalidDemonstrationError,
                       match=r'leaves the joint limits by more than 0.05 rad in 41 knots, first '
                             r'at knot 60 \(t = 0.600 s\): iiwa_joint_4 1e\+06 rad not in'):
        task.check_demonstration(Trajectory(xs=xs, us=demo.us, dt=demo.dt))
    xs = np.array(demo.xs)
    xs[100, 3] = 1e6
    with pytest.raises(InvalidDemonstrationError, match=r'in 1 knot, first at knot 100 '):
        task.check_demonstration(Trajectory(xs=xs, us=demo.us, dt=demo.dt))


def test_demonstration_faster_than_the_velocity_limits_is_rejected(task, demo):
    vlim = task.model.velocityLimit[0]
    xs = np.array(demo.xs)
    xs[20, task.nq] = 1.4 * vlim                         # below DEMO_VELOCITY_FACTOR x: kept
    assert task.check_demonstration(Trajectory(xs=xs, us=demo.us, dt=demo.dt))
    xs[30, task.nq] = -50.0
    with pytest.raises(InvalidDemonstrationError,
                       match=r'moves faster than 1.5 x the velocity limits in 1 knot, first at '
                             r'knot 30 \(t = 0.300 s\): iiwa_joint_1 -50 rad/s \(limit 1.4'):
        task.check_demonstration(Trajectory(xs=xs, us=demo.us, dt=demo.dt))


def test_rollout_starts_are_free_and_at_rest(task):
    starts = task.rollout_starts(np.random.default_rng(0), 4)
    assert len(starts) == 4
    for x in starts:
        assert x.shape == (14,) and np.all(x[7:] == 0)
        assert np.abs(x[:7] - task.scene.start).max() <= kuka.ROLLOUT_NOISE


def test_a_demonstration_of_a_scene_with_other_boxes_is_refused_in_a_short_message():
    from moirl_ros.core.errors import InvalidWeightsError
    from moirl_ros.core.irl import MoIrl
    kuka, changed = (get_task(n, obstacle_features='per_pair') for n in ('kuka', 'kuka_changed'))
    learner = MoIrl(kuka.make_ocp().feature_names)
    with pytest.raises(InvalidWeightsError) as info:
        learner.add_demonstration(changed.demonstration(), features=changed.make_ocp())
    text = str(info.value)
    assert text.startswith("its features are not the learner's: unknown ['running/obstacle_"
                           "iiwa_link_4_back', "), text
    assert 'and 29 more' in text and "'per_link', the default" in text and len(text) < 600, text
    with pytest.raises(InvalidWeightsError, match=r'and 29 more; with per-pair obstacle '
                       r"features \(named by the scene's boxes\)"):
        kuka.make_ocp().weights_from_dict(dict.fromkeys(changed.make_ocp().feature_names, 1.0))


def test_one_learner_learns_from_demonstrations_in_two_scenes():
    from moirl_ros.core.irl import MoIrl
    kuka, changed = get_task('kuka'), get_task('kuka_changed')
    learner = MoIrl(kuka.feature_names, options=kuka.irl_options())
    for task in (kuka, changed):
        ocp = task.make_ocp()
        learner.add_demonstration(task.demonstration(), features=ocp)
    record = learner.step()
    assert record.n_samples >= 2
    # The weights of one scene set the problem of the other, by name.
    w = dict(zip(kuka.feature_names, learner.weights))
    np.testing.assert_allclose(changed.make_ocp().weights_from_dict(w), learner.weights)
