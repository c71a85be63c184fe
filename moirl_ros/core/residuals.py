"""Capsule-box signed-distance residuals for Crocoddyl: compiled, or pure Python as a fallback.

The pip crocoddyl wheel has no ``ResidualModelPairCollision``. moirl_ros builds its own in C++
(``moirl_ros/native``, see setup.py's ``native_extensions()``); a Python residual makes an OC
solve 10-20 times slower (bench/bench_kuka_solve.py), so it is only the fallback for installs
without the extension.
Both compute the same exact segment-box distance (no sphere proxies) and the same Jacobian:

    r(q) = dist(segment(q), box) - radius        (nr = 1; < 0 in penetration)
    dr/dq = n^T J_p(q, t*)                        (t* and the witness point from calc)

where ``n`` is the derivative of the distance w.r.t. the witness point and ``J_p`` the Jacobian
of the witness point moving with the capsule's joint. By the envelope theorem ``t*`` is held
fixed. calc() reads ``oMi`` and calcDiff() reads ``J`` from the shared Pinocchio data, which the
action model has filled (as for Crocoddyl's own frame residuals).

Use :func:`capsule_box_residual`; ``backend='auto'`` takes the compiled residual when it is
importable and logs a note once when it falls back.
"""

from __future__ import annotations

import logging
import math

import crocoddyl
import numpy as np
import pinocchio as pin

try:  # the extension is optional: the package must import without it
    from moirl_ros.native import _native
except ImportError as exc:  # pragma: no cover - depends on the install
    _native = None
    _NATIVE_IMPORT_ERROR: ImportError | None = exc
else:
    _NATIVE_IMPORT_ERROR = None

_LOG = logging.getLogger(__name__)
_fallback_noted = False

BACKENDS = ('auto', 'native', 'python')


def native_available() -> bool:
    """Whether the compiled residual (moirl_ros.native._native) could be imported."""
    return _native is not None


def segment_box_distance(a: np.ndarray, b: np.ndarray,
                         half_extents: np.ndarray) -> tuple[float, float, np.ndarray]:
    """Exact signed distance from the segment a-b to the box ``|p_i| <= half_extents_i``.

    Same algorithm, branch for branch, as ``segmentBoxDistance`` in
    moirl_ros/native/capsule_box.cpp: a penetration test on the max of the six face lines
    (a 1-D linear programme, solved by enumerating ends and crossings), else the closed-form
    minimum of the squared distance on each piece between face crossings.

    Args:
        a: (3,) segment start, box frame.
        b: (3,) segment end, box frame.
        half_extents: (3,) half edge lengths, > 0.

    Returns:
        ``(distance, t, normal)``: signed distance (> 0 apart, < 0 penetration), parameter
        in [0, 1] of the witness point ``a + t (b - a)``, and (3,) ``d distance / d point``
        in the box frame.
    """
    a = [float(v) for v in a]
    b = [float(v) for v in b]
    h = [float(v) for v in half_extents]
    d = [b[i] - a[i] for i in range(3)]
    c, m = [], []
    for i in range(3):  # line k = 2 i + (s < 0): c_k + m_k t
        c += [a[i] - h[i], -a[i] - h[i]]
        m += [d[i], -d[i]]

    def f(t):
        return max(c[k] + m[k] * t for k in range(6))

    best_f, best_t = f(0.0), 0.0
    v = f(1.0)
    if v < best_f:
        best_f, best_t = v, 1.0
    for j in range(6):
        for k in range(j + 1, 6):
            if m[j] == m[k]:
                continue
            t = (c[k] - c[j]) / (m[j] - m[k])
            if not 0.0 < t < 1.0:
                continue
            v = f(t)
            if v < best_f:
                best_f, best_t = v, t
    if best_f < 0.0:
        eps = 1e-12 * (1.0 + abs(best_f))
        k_lo = k_hi = k_any = -1
        for k in range(6):
            if c[k] + m[k] * best_t < best_f - eps:
                continue
            if k_any < 0:
                k_any = k
            if k_lo < 0 or m[k] < m[k_lo]:
                k_lo = k
            if k_hi < 0 or m[k] > m[k_hi]:
                k_hi = k

        def line_normal(k):
            g = np.zeros(3)
            g[k // 2] = 1.0 if k % 2 == 0 else -1.0
            return g

        if 0.0 < best_t < 1.0 and m[k_lo] < 0.0 and m[k_hi] > 0.0:
            lam = m[k_hi] / (m[k_hi] - m[k_lo])
            normal = lam * line_normal(k_lo) + (1.0 - lam) * line_normal(k_hi)
        else:
            normal = line_normal(k_any)
        return best_f, best_t, normal

    knots = [0.0]
    for i in range(3):
        if d[i] == 0.0:
            continue
        for s in (1.0, -1.0):
            t = (s * h[i] - a[i]) / d[i]
            if 0.0 < t < 1.0:
                knots.append(t)
    knots.append(1.0)
    knots.sort()

    def sq_dist(t):
        g = 0.0
        for i in range(3):
            e = abs(a[i] + t * d[i]) - h[i]
            if e > 0.0:
                g += e * e
        return g

    best_g, best_t = math.inf, 0.0
    for lo, hi in zip(knots[:-1], knots[1:]):
        tm = 0.5 * (lo + hi)
        num = den = 0.0
        for i in range(3):
            p = a[i] + tm * d[i]
            if p > h[i]:
                alpha, beta = a[i] - h[i], d[i]
            elif p < -h[i]:
                alpha, beta = -a[i] - h[i], -d[i]
            else:
                continue
            num += alpha * beta
            den += beta * beta
        t = min(max(-num / den, lo), hi) if den > 0.0 else lo
        g = sq_dist(t)
        if g < best_g:
            best_g, best_t = g, t
    p = np.array([a[i] + best_t * d[i] for i in range(3)])
    hv = np.array(h)
    diff = p - np.clip(p, -hv, hv)
    dist = math.sqrt(best_g)
    if dist > 0.0:
        normal = diff / dist
    else:  # touching: the outward normal of the face the point lies on
        i_max = int(np.argmax(np.abs(p) - hv))
        normal = np.zeros(3)
        normal[i_max] = 1.0 if p[i_max] >= 0.0 else -1.0
    return dist, best_t, normal


class ResidualDataCapsuleBoxPy(crocoddyl.ResidualDataAbstract):
    """Data of :class:`ResidualModelCapsuleBoxPy` (same fields as the compiled data)."""

    def __init__(self, model: 'ResidualModelCapsuleBoxPy', collector) -> None:
        crocoddyl.ResidualDataAbstract.__init__(self, model, collector)
        self.pinocchio = collector.pinocchio
        self.t = 0.0
        self.point = np.zeros(3)
        self.lever = np.zeros(3)
        self.normal = np.zeros(3)
        self.J = np.zeros((6, model.state.nv))
        self.Jp = np.zeros((3, model.state.nv))


class ResidualModelCapsuleBoxPy(crocoddyl.ResidualModelAbstract):
    """Pure-Python twin of ``moirl_ros.native._native.ResidualModelCapsuleBox``.

    Args:
        state: crocoddyl.StateMultibody.
        joint_id: Pinocchio joint the capsule moves with.
        capsule_placement: capsule frame in the joint frame (segment on its z axis, centred).
        radius: capsule radius (m).
        length: segment length (m).
        box_placement: box frame in the world.
        half_extents: (3,) box half edge lengths (m).
        nu: control dimension.
    """

    def __init__(self, state, joint_id: int, capsule_placement: pin.SE3, radius: float,
                 length: float, box_placement: pin.SE3, half_extents, nu: int) -> None:
        crocoddyl.ResidualModelAbstract.__init__(self, state, 1, nu, True, False, False)
        if not 0 <= int(joint_id) < state.pinocchio.njoints:
            raise ValueError(f'joint_id {joint_id} is not a joint of the model '
                             f'({state.pinocchio.njoints} joints)')
        if not (radius >= 0.0 and length >= 0.0):
            raise ValueError('capsule radius and length must be >= 0')
        self._pin_model = state.pinocchio
        self.joint_id = int(joint_id)
        self.capsule_placement = pin.SE3(capsule_placement)
        self.radius = float(radius)
        self.length = float(length)
        self.box_placement = pin.SE3(box_placement)
        self.half_extents = half_extents

    @property
    def half_extents(self) -> np.ndarray:
        """(3,) box half edge lengths (m)."""
        return self._half_extents.copy()

    @half_extents.setter
    def half_extents(self, h) -> None:
        h = np.asarray(h, dtype=float).reshape(3)
        if not np.all(h > 0.0):
            raise ValueError('box half_extents must be > 0')
        self._half_extents = h

    def calc(self, data, x, u=None) -> None:
        oMi = data.pinocchio.oMi[self.joint_id]
        oMc = oMi * self.capsule_placement
        half = 0.5 * self.length * oMc.rotation[:, 2]
        a = oMc.translation - half
        b = oMc.translation + half
        box = self.box_placement
        dist, t, normal = segment_box_distance(box.actInv(a), box.actInv(b), self._half_extents)
        data.r[0] = dist - self.radius
        data.t = t
        data.point = a + t * (b - a)
        data.lever = data.point - oMi.translation
        data.normal = box.rotation @ normal

    def calcDiff(self, data, x, u=None) -> None:
        nv = self.state.nv
        data.J = pin.getJointJacobian(self._pin_model, data.pinocchio, self.joint_id,
                                      pin.LOCAL_WORLD_ALIGNED)
        # Witness-point velocity v_o + w x lever, t held fixed (envelope theorem).
        data.Jp = data.J[:3] + np.cross(data.J[3:].T, data.lever).T
        grad = data.normal @ data.Jp
        Rx = data.Rx  # a view; 1-D when nr = 1 (crocoddyl binding quirk)
        if Rx.ndim == 1:
            Rx[:nv] = grad
        else:
            Rx[0, :nv] = grad

    def createData(self, collector) -> ResidualDataCapsuleBoxPy:
        return ResidualDataCapsuleBoxPy(self, collector)


def capsule_box_residual(state, capsule, box, *, nu: int, backend: str = 'auto'):
    """Return the capsule-box residual for a robot capsule and an obstacle box.

    Args:
        state: crocoddyl.StateMultibody of the robot.
        capsule: :class:`moirl_ros.robots.Capsule`.
        box: :class:`moirl_ros.robots.Box`.
        nu: control dimension.
        backend: ``'native'`` (compiled; ImportError if missing), ``'python'`` (fallback) or
            ``'auto'`` (native if available, else python with a logged note).

    Returns:
        A crocoddyl.ResidualModelAbstract with nr = 1 for crocoddyl.CostModelResidual.

    Raises:
        ValueError: unknown backend.
        ImportError: ``backend='native'`` and the extension is not built.
    """
    global _fallback_noted
    if backend not in BACKENDS:
        raise ValueError(f'unknown residual backend {backend!r}; use one of {BACKENDS}')
    if backend == 'native' and _native is None:
        raise ImportError('moirl_ros.native._native is not built (run `python setup.py '
                          f'build_ext --inplace` or colcon build): {_NATIVE_IMPORT_ERROR}')
    args = (state, int(capsule.parent_joint), capsule.placement, float(capsule.radius),
            float(capsule.length), box.placement, np.asarray(box.half_extents, dtype=float),
            int(nu))
    if backend == 'python' or _native is None:
        if backend == 'auto' and not _fallback_noted:
            _LOG.warning('compiled capsule-box residual not available (%s); using the Python '
                         'fallback, 10-20x slower per OC solve', _NATIVE_IMPORT_ERROR)
            _fallback_noted = True
        return ResidualModelCapsuleBoxPy(*args)
    return _native.ResidualModelCapsuleBox(*args)
