"""The robot models: Pinocchio and MuJoCo agree, names resolve, bad names fail clearly."""

from moirl_ros.core.errors import InvalidSceneError, UnknownRobotError
from moirl_ros.robots import add_scene, Box, known_robots, load_robot, Scene
from moirl_ros.robots import iiwa14
import mujoco
import numpy as np
import pinocchio as pin
import pytest

TOL = 1e-10


@pytest.fixture(scope='module')
def iiwa():
    return load_robot('iiwa14')


@pytest.fixture(scope='module')
def mj(iiwa):
    m = mujoco.MjModel.from_xml_string(iiwa.mjcf())
    return m, mujoco.MjData(m)


def _random_states(model, n, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = rng.uniform(model.lowerPositionLimit, model.upperPositionLimit)
        v = rng.uniform(-model.velocityLimit, model.velocityLimit)
        yield q, v


def test_iiwa_table_data(iiwa):
    m = iiwa.model
    assert (m.nq, m.nv) == (7, 7)
    assert iiwa.joint_names == tuple(m.names[1:])
    np.testing.assert_allclose(m.effortLimit, [320, 320, 176, 176, 110, 40, 40])
    np.testing.assert_allclose(np.degrees(m.upperPositionLimit), [170, 120, 170, 120, 170, 120,
                                                                  175])
    np.testing.assert_allclose(m.lowerPositionLimit, -m.upperPositionLimit)
    d = m.createData()
    pin.framesForwardKinematics(m, d, np.zeros(7))
    # Straight up at q = 0: the offsets add up to 1.306 m including the flange.
    np.testing.assert_allclose(d.oMf[iiwa.ee_frame_id].translation, [0, 0, 1.306], atol=1e-12)
    assert 20.0 < sum(inertia.mass for inertia in m.inertias) < 25.0
    assert np.all(iiwa.q_home <= m.upperPositionLimit) and np.all(
        iiwa.q_home >= m.lowerPositionLimit)


def test_mjcf_has_torque_actuators(mj):
    m, _ = mj
    assert (m.nq, m.nv, m.nu) == (7, 7, 7)
    np.testing.assert_allclose(m.actuator_ctrlrange[:, 1], [320, 320, 176, 176, 110, 40, 40])
    np.testing.assert_allclose(m.actuator_ctrlrange[:, 0], -m.actuator_ctrlrange[:, 1])
    assert np.all(m.actuator_ctrllimited == 1)
    assert np.all(m.actuator_trntype == mujoco.mjtTrn.mjTRN_JOINT)
    assert np.all(m.actuator_gainprm[:, 0] == 1.0) and np.all(m.actuator_biasprm == 0.0)
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in range(m.nu)]
    assert tuple(names) == iiwa14.joint_names()


def test_kinematics_and_dynamics_agree_with_mujoco(iiwa, mj):
    m, d = mj
    model = iiwa.model
    data = model.createData()
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, iiwa.ee_frame)
    bodies = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, s.link) for s in iiwa14.LINKS]
    M_mj = np.zeros((m.nv, m.nv))
    for q, v in _random_states(model, 20):
        d.qpos[:], d.qvel[:] = q, v
        mujoco.mj_forward(m, d)
        pin.framesForwardKinematics(model, data, q)
        for j, b in enumerate(bodies, start=1):
            np.testing.assert_allclose(d.xpos[b], data.oMi[j].translation, atol=TOL)
            np.testing.assert_allclose(d.xmat[b].reshape(3, 3), data.oMi[j].rotation, atol=TOL)
        np.testing.assert_allclose(d.site_xpos[site], data.oMf[iiwa.ee_frame_id].translation,
                                   atol=TOL)
        mujoco.mj_fullM(m, d, M_mj)
        M_pin = pin.crba(model, data, q)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        np.testing.assert_allclose(M_mj, M_pin, atol=TOL)
        np.testing.assert_allclose(d.qfrc_bias, pin.rnea(model, data, q, v, np.zeros(7)),
                                   atol=TOL)


def test_forward_dynamics_agree(iiwa, mj):
    """A torque step: MuJoCo's qacc equals Pinocchio's ABA (limits are far away)."""
    m, d = mj
    model = iiwa.model
    data = model.createData()
    tau = np.array([10.0, -20.0, 5.0, 8.0, -2.0, 1.0, 0.5])
    d.qpos[:], d.qvel[:], d.ctrl[:] = iiwa.q_home, 0.1, tau
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.qacc, pin.aba(model, data, iiwa.q_home, np.full(7, 0.1), tau),
                               atol=1e-8)


def test_capsules_cover_links_and_match_mujoco(iiwa, mj):
    m, d = mj
    assert [c.link for c in iiwa.capsules] == [iiwa14.BASE_LINK] + [s.link for s in iiwa14.LINKS]
    data = iiwa.model.createData()
    q = iiwa.q_home
    pin.forwardKinematics(iiwa.model, data, q)
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    for cap in iiwa.capsules:
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, cap.name)
        a, b = cap.segment(data.oMi[cap.parent_joint])
        np.testing.assert_allclose(0.5 * (a + b), d.geom_xpos[g], atol=TOL)
        np.testing.assert_allclose(m.geom_size[g][:2], [cap.radius, cap.length / 2], atol=TOL)


def test_scene_boxes_and_goal_in_mjcf(iiwa):
    rot = pin.rpy.rpyToMatrix(0.1, 0.2, 0.3)
    scene = Scene(boxes=(Box('b0', [0.5, 0.0, 0.4], [0.05, 0.1, 0.2], rot),
                         Box('b1', [-0.5, 0.2, 0.3], [0.1, 0.1, 0.1])), goal=[0.4, 0.3, 0.6])
    m = mujoco.MjModel.from_xml_string(iiwa.mjcf(scene))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, 'obstacle_b0')
    assert g >= 0 and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
    np.testing.assert_allclose(m.geom_size[g], [0.05, 0.1, 0.2])
    np.testing.assert_allclose(d.geom_xmat[g].reshape(3, 3), rot, atol=1e-12)
    np.testing.assert_allclose(d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE,
                                                             'goal')], [0.4, 0.3, 0.6])


def test_obstacle_contact_is_detected_by_mujoco(iiwa):
    """A box through link 4 at q_home makes robot-obstacle contacts, and only those."""
    data = iiwa.model.createData()
    pin.forwardKinematics(iiwa.model, data, iiwa.q_home)
    centre = data.oMi[4].translation
    m = mujoco.MjModel.from_xml_string(
        iiwa.mjcf(Scene(boxes=(Box('hit', centre, [0.05, 0.05, 0.05]),))))
    d = mujoco.MjData(m)
    d.qpos[:] = iiwa.q_home
    mujoco.mj_forward(m, d)
    assert d.ncon > 0
    box = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, 'obstacle_hit')
    assert all(box in (c.geom1, c.geom2) for c in d.contact[:d.ncon])
    m0 = mujoco.MjModel.from_xml_string(iiwa.mjcf())
    d0 = mujoco.MjData(m0)
    d0.qpos[:] = iiwa.q_home
    mujoco.mj_forward(m0, d0)
    assert d0.ncon == 0


def test_bad_scene_input():
    with pytest.raises(InvalidSceneError, match='half_extents'):
        Box('x', [0, 0, 0], [0.1, -0.1, 0.1])
    with pytest.raises(InvalidSceneError, match='duplicate'):
        add_scene(iiwa14.mjcf(), boxes=[Box('x', [1, 0, 0], [0.1] * 3)] * 2)


def test_panda_by_name_has_fingers_locked():
    panda = load_robot('panda')
    assert panda.model.nq == 7 and len(panda.joint_names) == 7
    assert all('finger' not in n for n in panda.joint_names)
    assert panda.model.existFrame(panda.ee_frame)
    assert len(panda.capsules) == 7 and panda.q_home.shape == (7,)
    with pytest.raises(NotImplementedError, match='iiwa14'):
        panda.mjcf()


def test_unknown_robot_names_the_known_ones():
    with pytest.raises(UnknownRobotError) as info:
        load_robot('r2d2')
    msg = str(info.value)
    assert "'r2d2'" in msg and 'iiwa14' in msg and 'panda' in msg
    assert set(known_robots()) >= {'iiwa14', 'panda'}
    assert load_robot('KUKA').name == 'iiwa14'
