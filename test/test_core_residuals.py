"""Capsule-box residuals: exact distances, compiled == Python, Jacobians == finite differences."""

import logging
import os

import crocoddyl
from moirl_ros.core import residuals
from moirl_ros.core.residuals import (capsule_box_residual, native_available,
                                      ResidualModelCapsuleBoxPy, segment_box_distance)
from moirl_ros.robots import Box, load_robot
import numpy as np
import pinocchio as pin
import pytest

needs_native = pytest.mark.skipif(not native_available(),
                                  reason='moirl_ros.native._native not built')


def _box_sdf(p, h):
    """(n, 3) points -> (n,) signed distance to the box |p_i| <= h_i."""
    e = np.abs(p) - h
    return np.linalg.norm(np.maximum(e, 0.0), axis=1) + np.minimum(e.max(axis=1), 0.0)


def _random_segments(n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        h = rng.uniform(0.05, 0.4, 3)
        a = rng.uniform(-0.8, 0.8, 3)
        # Mix long, short, axis-parallel and through-the-box segments.
        kind = rng.integers(4)
        if kind == 0:
            b = rng.uniform(-0.8, 0.8, 3)
        elif kind == 1:
            b = a + rng.normal(0.0, 0.05, 3)
        elif kind == 2:
            b = a.copy()
            b[rng.integers(3)] += rng.uniform(-1.0, 1.0)
        else:
            b = -a * rng.uniform(0.5, 1.5)
        yield a, b, h


def test_native_extension_is_built():
    if os.environ.get('MOIRL_ROS_NO_NATIVE', '') not in ('', '0'):
        pytest.skip('MOIRL_ROS_NO_NATIVE set: the Python fallback is the intended backend')
    assert native_available(), f'build it: python setup.py build_ext --inplace ' \
                               f'({residuals._NATIVE_IMPORT_ERROR})'


def test_segment_box_distance_is_exact():
    """The analytic minimum is a lower bound of dense samples and within sampling error."""
    ts = np.linspace(0.0, 1.0, 20001)
    n_inside = 0
    for a, b, h in _random_segments(300, seed=1):
        dist, t, normal = segment_box_distance(a, b, h)
        samples = _box_sdf(a + ts[:, None] * (b - a), h)
        assert dist <= samples.min() + 1e-12
        # Sampling error: the segment moves at most |b - a| / 20000 between samples.
        assert samples.min() - dist <= np.linalg.norm(b - a) / 20000 + 1e-12
        assert 0.0 <= t <= 1.0
        assert _box_sdf((a + t * (b - a))[None], h)[0] == pytest.approx(dist, abs=1e-12)
        assert np.linalg.norm(normal) <= 1.0 + 1e-12
        n_inside += dist < 0.0
    assert 30 < n_inside < 270  # both branches exercised


def test_segment_box_known_values():
    h = np.array([0.1, 0.2, 0.3])
    d, t, n = segment_box_distance(np.array([0.0, 0, 1]), np.array([0.0, 0, -1]), h)
    assert d == pytest.approx(-0.1) and np.allclose(np.abs(n), [1, 0, 0])
    d, t, n = segment_box_distance(np.array([0.5, 0.5, 1]), np.array([0.5, 0.5, -1]), h)
    assert d == pytest.approx(0.5) and np.allclose(n, [0.8, 0.6, 0.0])
    d, t, n = segment_box_distance(np.array([0.4, 0.0, 0.0]), np.array([0.4, 0.0, 0.0]), h)
    assert (d, t) == (pytest.approx(0.3), 0.0) and np.allclose(n, [1, 0, 0])


@needs_native
def test_native_segment_box_matches_python():
    for a, b, h in _random_segments(300, seed=2):
        d_py, t_py, n_py = segment_box_distance(a, b, h)
        d_c, t_c, n_c = residuals._native.segment_box_distance(a, b, h)
        assert d_c == pytest.approx(d_py, abs=1e-14)
        assert t_c == pytest.approx(t_py, abs=1e-12)
        np.testing.assert_allclose(n_c, n_py, atol=1e-12)


@pytest.fixture(scope='module')
def iiwa():
    return load_robot('iiwa14')


def _collector(model):
    data = model.createData()
    return data, crocoddyl.DataCollectorMultibody(data)


def _eval(res, model, data, rdata, q):
    x = np.concatenate([q, np.zeros(model.nv)])
    u = np.zeros(model.nv)
    pin.forwardKinematics(model, data, q)
    pin.computeJointJacobians(model, data, q)
    res.calc(rdata, x, u)
    res.calcDiff(rdata, x, u)
    return float(rdata.r[0]), np.array(rdata.Rx).reshape(-1).copy()


def _cases(iiwa, n, seed):
    """Random configurations with a box near a random wrist capsule (near, touching, deep)."""
    rng = np.random.default_rng(seed)
    model = iiwa.model
    data = model.createData()
    for _ in range(n):
        q = rng.uniform(model.lowerPositionLimit, model.upperPositionLimit) * 0.8
        cap = iiwa.capsules[rng.integers(4, 8)]
        pin.forwardKinematics(model, data, q)
        a, b = cap.segment(data.oMi[cap.parent_joint])
        centre = 0.5 * (a + b) + rng.normal(0.0, 0.12, 3)
        rot = pin.rpy.rpyToMatrix(*rng.uniform(-np.pi, np.pi, 3))
        yield q, cap, Box('b', centre, rng.uniform(0.03, 0.15, 3), rot)


def test_python_residual_jacobian_matches_finite_differences(iiwa):
    model = iiwa.model
    state = crocoddyl.StateMultibody(model)
    data, coll = _collector(model)
    eps = 1e-6
    for q, cap, box in _cases(iiwa, 40, seed=3):
        res = capsule_box_residual(state, cap, box, nu=model.nv, backend='python')
        assert isinstance(res, ResidualModelCapsuleBoxPy)
        rdata = res.createData(coll)
        r0, Rx = _eval(res, model, data, rdata, q)
        fd = np.zeros(model.nv)
        for k in range(model.nv):
            dq = np.zeros(model.nv)
            dq[k] = eps
            fd[k] = (_eval(res, model, data, rdata, q + dq)[0]
                     - _eval(res, model, data, rdata, q - dq)[0]) / (2 * eps)
        np.testing.assert_allclose(Rx[:model.nv], fd, atol=2e-6)
        assert np.all(Rx[model.nv:] == 0.0)


@needs_native
def test_native_residual_matches_python(iiwa):
    model = iiwa.model
    state = crocoddyl.StateMultibody(model)
    data, coll = _collector(model)
    n_pen = 0
    for q, cap, box in _cases(iiwa, 200, seed=4):
        res_c = capsule_box_residual(state, cap, box, nu=model.nv, backend='native')
        res_p = capsule_box_residual(state, cap, box, nu=model.nv, backend='python')
        assert type(res_c).__name__ == 'ResidualModelCapsuleBox'
        rd_c, rd_p = res_c.createData(coll), res_p.createData(coll)
        r_c, Rx_c = _eval(res_c, model, data, rd_c, q)
        r_p, Rx_p = _eval(res_p, model, data, rd_p, q)
        assert r_c == pytest.approx(r_p, abs=1e-12)
        np.testing.assert_allclose(Rx_c, Rx_p, atol=1e-10)
        np.testing.assert_allclose(rd_c.point, rd_p.point, atol=1e-12)
        n_pen += r_c < 0.0
    assert n_pen > 10


@pytest.mark.parametrize('backend', ['python', pytest.param('native', marks=needs_native)])
def test_cost_gradient_through_action_model(iiwa, backend):
    """In a CostModelResidual with a barrier, the action model's Lx is the cost's gradient.

    This also checks that the action model leaves oMi and J in the shared Pinocchio data.
    """
    model = iiwa.model
    state = crocoddyl.StateMultibody(model)
    act = crocoddyl.ActivationModelQuadraticBarrier(
        crocoddyl.ActivationBounds(np.array([0.1]), np.array([1e10])))
    costs = crocoddyl.CostModelSum(state, model.nv)
    q, cap, box = next(iter(_cases(iiwa, 1, seed=5)))
    box = Box('b', box.position, box.half_extents, box.rotation)
    costs.addCost('obstacle', crocoddyl.CostModelResidual(
        state, act, capsule_box_residual(state, cap, box, nu=model.nv, backend=backend)), 1.0)
    dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(
        state, crocoddyl.ActuationModelFull(state), costs)
    dad = dam.createData()
    x = np.concatenate([q, np.full(model.nv, 0.1)])
    u = np.ones(model.nv)

    def cost(xx):
        dam.calc(dad, xx, u)
        return dad.cost

    c0 = cost(x)
    dam.calcDiff(dad, x, u)
    assert c0 > 0.0  # the box is within the activation margin
    Lx = dad.Lx.copy()
    fd = np.array([(cost(x + e) - cost(x - e)) / 2e-6 for e in np.eye(2 * model.nv) * 1e-6])
    np.testing.assert_allclose(Lx, fd, atol=1e-6 * max(1.0, np.abs(fd).max()))
    # Terminal model path (calc(data, x) / calcDiff(data, x)).
    dam.calc(dad, x)
    dam.calcDiff(dad, x)
    np.testing.assert_allclose(dad.Lx, Lx, atol=1e-12)


def test_backend_selection(iiwa, caplog, monkeypatch):
    state = crocoddyl.StateMultibody(iiwa.model)
    box = Box('b', [0.5, 0.0, 0.5], [0.1, 0.1, 0.1])
    cap = iiwa.capsules[-1]
    with pytest.raises(ValueError, match='unknown residual backend'):
        capsule_box_residual(state, cap, box, nu=7, backend='gpu')
    # Without the extension, 'auto' falls back with a note and 'native' fails clearly.
    monkeypatch.setattr(residuals, '_native', None)
    monkeypatch.setattr(residuals, '_fallback_noted', False)
    with caplog.at_level(logging.WARNING, logger='moirl_ros.core.residuals'):
        res = capsule_box_residual(state, cap, box, nu=7)
    assert isinstance(res, ResidualModelCapsuleBoxPy)
    assert 'Python fallback' in caplog.text
    with pytest.raises(ImportError, match='build_ext'):
        capsule_box_residual(state, cap, box, nu=7, backend='native')


@needs_native
def test_native_residual_rejects_bad_geometry(iiwa):
    state = crocoddyl.StateMultibody(iiwa.model)
    native = residuals._native.ResidualModelCapsuleBox
    with pytest.raises(Exception, match='half_extents'):
        native(state, 7, pin.SE3.Identity(), 0.05, 0.1, pin.SE3.Identity(),
               np.array([0.1, 0.0, 0.1]), 7)
    with pytest.raises(Exception, match='joint_id'):
        native(state, 42, pin.SE3.Identity(), 0.05, 0.1, pin.SE3.Identity(),
               np.array([0.1, 0.1, 0.1]), 7)
    res = native(state, 7, pin.SE3.Identity(), 0.05, 0.1, pin.SE3.Identity(),
                 np.array([0.1, 0.1, 0.1]), 7)
    res.half_extents = np.array([0.2, 0.3, 0.4])
    np.testing.assert_allclose(res.half_extents, [0.2, 0.3, 0.4])
