"""Cartesian impedance control of a torque-controlled arm: hand-guiding by a dragged handle.

The stand-in for kinesthetic teaching: a person drags a handle (a point in the world) and the
end effector follows it on a spring, the rest of the arm compliant. The torque, all from the
project's Pinocchio model (:mod:`moirl_ros.robots`), is

    tau = g(q)                                            gravity compensation
        + J_p^T (F(q, x_h - x) - D(q) xdot)               spring to the handle, damped
        - c M(q) qdot                                     joint damping
        + N^T M(q) (w_p^2 (q_p - q) - 2 w_p qdot)         weak posture, in the null space
        + tau_limits(q, qdot)                             joint-limit avoidance
        + sum J_c^T F_c                                   box avoidance
    clamped to the effort limits,

where ``J_p`` is the (3, nq) translational Jacobian of the end effector, ``F = K(q) (x_h -
x)`` capped at ``D(q) max_speed`` and ``max_force``, ``D(q) = 2 zeta sqrt(K(q) Lambda(q))``
with ``Lambda = (J_p M^-1 J_p^T)^-1`` its effective mass (critically damped in every
direction, whatever the configuration; ``K(q)`` is ``stiffness`` softened along directions
too light for ``max_frequency``), ``N^T = I - J_p^T Lambda J_p M^-1``
the dynamically consistent null-space projector. Joint-space terms are accelerations scaled by
the joint's inertia (a uniform N m/rad or N m s/rad would be stable on the shoulder and
unstable on the 0.001 kg m^2 wrist at a 250 Hz control rate). Within ``limit_margin`` of a
limit a joint gets a critically damped repulsive torque ``M_ii (w_l^2 (margin - d) - 2 w_l
min(ddot, 0))``; within ``box_margin`` of a box each capsule gets a force along the box's
outward normal at the capsule's closest point, ``k_b (margin - d) - D_b min(ddot, 0)``,
``D_b`` critical for that point's effective mass, mapped by the point's Jacobian. The handle's
orientation, when it has one, is the target of a rotational spring (``orientation_frequency``;
without one the wrist is free) ``J_r^T I_r(q) (w_o^2 log(R_0 R^T) - 2 w_o
omega)``, and the posture then acts in the null space of the full pose. Each joint above
``speed_fraction`` of its velocity limit is braked, ``- b M_ii (|qdot| - f qdot_max)+``.

Why these defaults: docs/design/hand_guide.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
import math

from moirl_ros.core import residuals
from moirl_ros.core.errors import InvalidCommandError, InvalidOptionsError
from moirl_ros.robots import Box, RobotModel
import numpy as np
import pinocchio as pin

#: Largest effective mass (kg) the damping is computed for: near a singularity Lambda grows
#: without bound along the direction the arm cannot move, and so would D.
MAX_EFFECTIVE_MASS = 50.0
#: Largest omega x control period of the spring, box and limit modes when the period is known:
#: with a period of delay on top of the zero-order hold, 0.31 held and 0.63 oscillated (the
#: iiwa in MuJoCo at 100 and 50 Hz, docs/design/hand_guide.md).
SAFE_OMEGA_PERIOD = 0.3


@dataclass(frozen=True)
class ImpedanceGains:
    """Gains of :class:`ImpedanceController`; checked on construction.

    Attributes:
        stiffness: handle spring K (N/m), > 0.
        damping_ratio: zeta of the handle spring and of the box barrier on the effective mass
            they act on (1 = critical), > 0.
        max_force: largest spring force (N), > 0: a handle far away pulls with this.
        max_frequency: highest natural frequency of the spring (Hz), > 0: along a direction
            where the end effector's effective mass m is below K / (2 pi f)^2 the stiffness
            is m (2 pi f)^2, so the loop stays stable at a control period and delay of a few
            ms.
        max_speed: the speed the spring pulls the end effector toward a handle far away
            (m/s), > 0: the spring force is at most D(q) max_speed.
        joint_damping: c (1/s), >= 0: the torque -c M(q) qdot slows every joint at rate c.
        orientation_frequency: natural frequency of the spring that holds the end effector's
            orientation at the one it had when guiding started (Hz), critically damped on the
            rotational inertia of each direction and at most max_frequency, >= 0; 0 leaves
            the wrist free, as it is for a handle without an orientation (docs/design/
            hand_guide.md#orientation-and-joint-speeds).
        posture_frequency: natural frequency of the null-space posture spring, critically
            damped (Hz), >= 0.
        speed_fraction: fraction of a joint's velocity limit above which it is braked, > 0.
        speed_damping: rate (1/s) of that brake on the speed above the fraction, >= 0: the
            wrist's light self-motions near its singularity stay within the velocity limits a
            recorded take is checked against.
        limit_margin: distance from a joint limit where the repulsion starts (rad), > 0 and
            less than half of every joint's range.
        limit_frequency: natural frequency of the joint-limit repulsion (Hz), >= 0.
        box_margin: distance of a capsule from a box where the repulsion starts (m), > 0.
        box_stiffness: k_b of the box repulsion (N/m), >= 0.
    """

    stiffness: float = 2000.0
    damping_ratio: float = 1.0
    max_force: float = 100.0
    max_frequency: float = 5.0
    max_speed: float = 0.5
    joint_damping: float = 2.0
    orientation_frequency: float = 3.0
    posture_frequency: float = 0.5
    speed_fraction: float = 0.5
    speed_damping: float = 15.0
    limit_margin: float = 0.1
    limit_frequency: float = 6.0
    box_margin: float = 0.05
    box_stiffness: float = 5000.0

    #: name -> (must be > 0, else >= 0)
    _STRICT = ('stiffness', 'damping_ratio', 'max_force', 'max_frequency', 'max_speed',
               'speed_fraction',
               'limit_margin', 'box_margin')

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            strict = f.name in self._STRICT
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not (number and math.isfinite(value) and (value > 0 if strict else value >= 0)):
                raise InvalidOptionsError.out_of_range(
                    'ImpedanceGains', f.name, value,
                    'a finite number > 0' if strict else 'a finite number >= 0')
            object.__setattr__(self, f.name, float(value))


@dataclass(frozen=True)
class ImpedanceTerms:
    """What the last :meth:`ImpedanceController.torque` computed, for logs and tests.

    Attributes:
        ee_position: (3,) end-effector position (m).
        spring_force: (3,) spring force on the end effector after the clamp (N), before it
            yields to a box.
        torque: (nq,) the command, after the effort clamp (N m).
        saturated: whether the effort clamp cut a joint's torque.
        box_distance: smallest capsule-box distance (m), or a lower bound of it when it is
            beyond box_margin; inf without boxes.
        limit_active: (nq,) bool, joints within limit_margin of a limit.
    """

    ee_position: np.ndarray
    spring_force: np.ndarray
    torque: np.ndarray
    saturated: bool
    box_distance: float
    limit_active: np.ndarray


def capsule_box_distances(robot: RobotModel, data: pin.Data, boxes: Sequence[Box], *,
                          within: float = math.inf
                          ) -> tuple[list[tuple[int, int, float, np.ndarray, np.ndarray]],
                                     float]:
    """Signed distances of the robot's moving capsules to boxes at the kinematics in ``data``.

    Uses the same exact segment-box distance as the OC residuals (moirl_ros.native, or its
    Python twin). A pair whose bounding spheres are farther apart than ``within`` is not
    computed (the sphere gap is a lower bound of its distance).

    Args:
        robot: the robot model.
        data: Pinocchio data whose ``oMi`` holds the configuration (forward kinematics done).
        boxes: obstacle boxes.
        within: pairs that may be closer than this (m) are computed.

    Returns:
        ``(pairs, closest)``: per computed pair (capsule index, box index, distance (m, < 0 in
        penetration), (3,) closest point on the capsule's axis (world), (3,) unit outward
        normal of the box there (world)), for the capsules a joint moves; and the smallest
        distance, or lower bound, over all pairs (inf without boxes).
    """
    dist_fn = (residuals._native.segment_box_distance if residuals.native_available()
               else residuals.segment_box_distance)
    pairs = []
    if not boxes:
        return pairs, math.inf
    caps = [(i, c) for i, c in enumerate(robot.capsules) if c.parent_joint != 0]  # base: fixed
    a_w = np.empty((len(caps), 3))                                          # segment ends
    b_w = np.empty((len(caps), 3))
    for k, (_, c) in enumerate(caps):
        oMi = data.oMi[c.parent_joint]
        rot, pos = oMi.rotation, oMi.translation
        centre = rot @ c.placement.translation + pos
        half = (0.5 * c.length) * (rot @ c.placement.rotation[:, 2])
        a_w[k] = centre - half
        b_w[k] = centre + half
    reach = np.array([0.5 * c.length + c.radius for _, c in caps])          # (nc,)
    closest = math.inf
    for j, box in enumerate(boxes):
        R, c, h = box.rotation, box.position, box.half_extents
        a_l, b_l = (a_w - c) @ R, (b_w - c) @ R                             # box frame
        # Distance of each capsule's bounding sphere to the box: a lower bound, cheap.
        outside = np.maximum(np.abs(0.5 * (a_l + b_l)) - h, 0.0)
        gaps = np.sqrt((outside * outside).sum(axis=1)) - reach
        near = gaps < within
        if not near.all():
            closest = min(closest, float(gaps[~near].min()))
        for k in np.flatnonzero(near):
            dist, t, normal = dist_fn(a_l[k], b_l[k], h)
            i, cap = caps[k]
            dist = float(dist) - cap.radius
            closest = min(closest, dist)
            point = a_w[k] + float(t) * (b_w[k] - a_w[k])
            pairs.append((i, j, dist, point, R @ np.asarray(normal, dtype=float)))
    return pairs, closest


class ImpedanceController:
    """Hand-guiding torque of an arm: the end effector on a spring to a handle.

    See the module docstring for the control law.

    Args:
        robot: the robot model (:func:`moirl_ros.robots.load_robot`).
        gains: the gains; default :class:`ImpedanceGains` ().
        boxes: obstacle boxes to keep away from.
        posture: (nq,) null-space posture (rad); default the robot's home configuration.

    Raises:
        InvalidOptionsError: limit_margin is not less than half of a joint's range.
        InvalidCommandError: posture is not nq finite numbers.
    """

    def __init__(self, robot: RobotModel, *, gains: ImpedanceGains | None = None,
                 boxes: Sequence[Box] = (), posture: Sequence[float] | np.ndarray | None = None
                 ) -> None:
        self.robot = robot
        self.gains = ImpedanceGains() if gains is None else gains
        if not isinstance(self.gains, ImpedanceGains):
            raise InvalidOptionsError(f'gains must be ImpedanceGains, got {self.gains!r}')
        model = robot.model
        self._model = model
        self._data = model.createData()
        self.nq = model.nq
        self._lo = np.array(model.lowerPositionLimit, dtype=float)
        self._hi = np.array(model.upperPositionLimit, dtype=float)
        half_range = 0.5 * float(np.min(self._hi - self._lo))
        if not self.gains.limit_margin < half_range:
            raise InvalidOptionsError.out_of_range(
                'ImpedanceGains', 'limit_margin', self.gains.limit_margin,
                f'less than half the smallest joint range of {robot.name} ({half_range:.4g} rad)')
        self._effort = np.array(model.effortLimit, dtype=float)
        self._velocity = np.array(model.velocityLimit, dtype=float)
        self._lower = np.tril_indices(self.nq, -1)
        self._ee = robot.ee_frame_id
        self._boxes: tuple[Box, ...] = tuple(boxes)
        self.set_posture(robot.q_home if posture is None else posture)
        self.last: ImpedanceTerms | None = None

    # ------------------------------------------------------------------ settings
    @property
    def boxes(self) -> tuple[Box, ...]:
        """The obstacle boxes kept away from."""
        return self._boxes

    def set_boxes(self, boxes: Sequence[Box]) -> None:
        """Replace the obstacle boxes (a new scene)."""
        self._boxes = tuple(boxes)

    @property
    def posture(self) -> np.ndarray:
        """Null-space posture target: (nq,) rad, a copy."""
        return self._posture.copy()

    def set_posture(self, q: Sequence[float] | np.ndarray) -> None:
        """Set the null-space posture, e.g. the configuration the guiding started from.

        Args:
            q: (nq,) configuration (rad).

        Raises:
            InvalidCommandError: not nq finite numbers.
        """
        self._posture = self._vector(q, 'posture')

    # ------------------------------------------------------------------ control
    def ee_position(self, q: Sequence[float] | np.ndarray) -> np.ndarray:
        """(3,) end-effector position (m) at configuration ``q`` (nq,)."""
        q = self._vector(q, 'q')
        pin.framesForwardKinematics(self._model, self._data, q)
        return self._data.oMf[self._ee].translation.copy()

    def torque(self, q: Sequence[float] | np.ndarray, v: Sequence[float] | np.ndarray,
               handle: Sequence[float] | np.ndarray, *, period: float | None = None,
               orientation: np.ndarray | None = None) -> np.ndarray:
        """Return the hand-guiding torque at state (q, v) for a handle at ``handle``.

        Args:
            q: (nq,) joint positions (rad), in the robot's joint order.
            v: (nq,) joint velocities (rad/s).
            handle: (3,) handle position in the world (m).
            orientation: (3, 3) the handle's orientation in the world, the target of the
                orientation spring (orientation_frequency); None: the wrist is free.
            period: how long the torque will act (s), when known (the measured control
                period): max_frequency and limit_frequency are lowered to
                :data:`SAFE_OMEGA_PERIOD` / (2 pi period), so a loop slowed down (a loaded
                machine) softens instead of going unstable. None: as the gains say.

        Returns:
            (nq,) joint torques (N m), within the robot's effort limits; :attr:`last` holds
            the terms.

        Raises:
            InvalidCommandError: an argument of the wrong length or not finite (named).
        """
        q = self._vector(q, 'q')
        v = self._vector(v, 'v')
        x_h = np.asarray(handle, dtype=float).reshape(-1)
        if x_h.shape != (3,) or not np.isfinite(x_h).all():
            raise InvalidCommandError(f'handle must be 3 finite numbers (m), got '
                                      f'{np.asarray(handle).tolist()}')
        g_ = self.gains
        model, data = self._model, self._data
        # Kinematics, joint Jacobians, M (upper triangle) in one pass; then g(q) and M^-1.
        pin.computeAllTerms(model, data, q, v)
        pin.updateFramePlacements(model, data)
        lower = self._lower
        M = data.M.copy()
        M[lower] = M.T[lower]                    # Pinocchio fills the upper triangle only
        gravity = pin.computeGeneralizedGravity(model, data, q)
        Minv = pin.computeMinverse(model, data, q).copy()
        Minv[lower] = Minv.T[lower]

        x = data.oMf[self._ee].translation.copy()
        J6 = pin.getFrameJacobian(model, data, self._ee, pin.LOCAL_WORLD_ALIGNED)
        J = J6[:3]
        xdot = J @ v

        # Handle spring, clamped; damping critical on the effective mass Lambda(q).
        A = J @ Minv @ J.T                       # (3, 3) Lambda^-1
        a, U = np.linalg.eigh(A)
        a = np.maximum(a, 1.0 / MAX_EFFECTIVE_MASS)
        mass = 1.0 / a                           # effective masses along U's columns
        # Softer along light directions: no mode faster than max_frequency (control delay).
        w_max = 2.0 * math.pi * g_.max_frequency
        w_lim = 2.0 * math.pi * g_.limit_frequency
        if period is not None and period > 0.0 and math.isfinite(period):
            w_max = min(w_max, SAFE_OMEGA_PERIOD / period)
            w_lim = min(w_lim, SAFE_OMEGA_PERIOD / period)
        k = np.minimum(g_.stiffness, mass * w_max * w_max)
        d = 2.0 * g_.damping_ratio * np.sqrt(k * mass)
        D = (U * d) @ U.T
        # The spring as a speed the damping drives toward, K e = D (D^-1 K e), capped at
        # max_speed: a handle far away is approached at that speed, never flung at.
        v_des = U @ ((k / d) * (U.T @ (x_h - x)))
        speed = float(np.linalg.norm(v_des))
        if speed > g_.max_speed:
            v_des *= g_.max_speed / speed
        force = D @ v_des
        norm = float(np.linalg.norm(force))
        if norm > g_.max_force:
            force *= g_.max_force / norm
        tau_spring = J.T @ force
        tau = gravity - J.T @ (D @ xdot)

        # Joint damping, as a rate: M qdot so the wrist's 0.001 kg m^2 gets its share only.
        tau -= g_.joint_damping * (M @ v)
        # A brake on each joint above speed_fraction of its velocity limit.
        start = g_.speed_fraction * self._velocity
        excess = np.sign(v) * np.maximum(np.abs(v) - start, 0.0)
        brake = g_.speed_damping
        if period is not None and period > 0.0 and math.isfinite(period):
            brake = min(brake, 0.1 / period)  # a slow loop brakes less, as w above
        tau -= brake * np.diag(M) * excess

        # The handle's orientation, on a critically damped rotational spring per direction's
        # inertia: the wrist follows it instead of swinging (docs/design/hand_guide.md).
        task_J = J
        if g_.orientation_frequency > 0.0 and orientation is not None:
            Jr = J6[3:]
            Ar = Jr @ Minv @ Jr.T
            ar, Ur = np.linalg.eigh(Ar)
            inertia = 1.0 / np.maximum(ar, 1.0 / MAX_EFFECTIVE_MASS)
            wr = min(2.0 * math.pi * g_.orientation_frequency, w_max)
            error = pin.log3(orientation @ data.oMf[self._ee].rotation.T)  # world frame
            omega = Jr @ v
            moment = Ur @ (inertia * (wr * wr * (Ur.T @ error)
                                      - 2.0 * g_.damping_ratio * wr * (Ur.T @ omega)))
            tau += Jr.T @ moment
            task_J = J6

        # Weak posture in the null space of the end-effector task.
        if g_.posture_frequency > 0.0:
            wp = 2.0 * math.pi * g_.posture_frequency
            At = task_J @ Minv @ task_J.T
            at, Ut = np.linalg.eigh(At)
            Lam = (Ut / np.maximum(at, 1.0 / MAX_EFFECTIVE_MASS)) @ Ut.T
            NT = np.eye(self.nq) - task_J.T @ Lam @ task_J @ Minv
            tau += NT @ (M @ (wp * wp * (self._posture - q) - 2.0 * wp * v))

        # Joint limits: a critically damped push back within the margin, per joint inertia.
        m_ii = np.diag(M)
        margin = g_.limit_margin
        d_lo, d_hi = q - self._lo, self._hi - q
        active = (d_lo < margin) | (d_hi < margin)
        if w_lim > 0.0 and active.any():
            wl = w_lim
            lo = d_lo < margin
            hi = d_hi < margin
            push = np.zeros(self.nq)
            push[lo] = wl * wl * (margin - d_lo[lo]) - 2.0 * wl * np.minimum(v[lo], 0.0)
            push[hi] = -(wl * wl * (margin - d_hi[hi]) + 2.0 * wl * np.maximum(v[hi], 0.0))
            tau += m_ii * push

        # Boxes, within the margin of each capsule's closest point: the spring yields (the
        # part of its torque that accelerates the point into the box goes, in proportion to
        # the depth in the margin, all of it at contact), and a critically damped repulsion,
        # no faster than max_frequency on that point's effective mass, pushes it back.
        pairs, closest = capsule_box_distances(self.robot, data, self._boxes,
                                               within=g_.box_margin)
        for i, _, dist, point, normal in pairs:
            if dist >= g_.box_margin:
                continue
            joint = self.robot.capsules[i].parent_joint
            Jj = pin.getJointJacobian(model, data, joint, pin.LOCAL_WORLD_ALIGNED)
            lever = point - data.oMi[joint].translation
            Jc = Jj[:3] + np.cross(Jj[3:].T, lever).T        # (3, nq) point Jacobian
            jn = normal @ Jc                                  # (nq,) d dist / dq
            inv_mass = max(float(jn @ Minv @ jn), 1.0 / MAX_EFFECTIVE_MASS)
            depth = min(1.0, (g_.box_margin - dist) / g_.box_margin)
            inward = float(jn @ (Minv @ tau_spring))          # the spring's d2 dist / dt2
            if inward < 0.0:
                tau_spring -= (depth * inward / inv_mass) * jn
            if g_.box_stiffness > 0.0:
                m_point = 1.0 / inv_mass
                kb = min(g_.box_stiffness, m_point * w_max * w_max)
                db = 2.0 * g_.damping_ratio * math.sqrt(kb * m_point)
                rate = float(jn @ v)                          # d dist / dt
                tau += (kb * (g_.box_margin - dist) - db * min(rate, 0.0)) * jn
        tau += tau_spring

        out = np.clip(tau, -self._effort, self._effort)
        self.last = ImpedanceTerms(ee_position=x, spring_force=force, torque=out,
                                   saturated=bool(np.any(out != tau)), box_distance=closest,
                                   limit_active=active)
        return out

    # ------------------------------------------------------------------ helpers
    def _vector(self, values, label: str) -> np.ndarray:
        try:
            arr = np.asarray(values, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise InvalidCommandError(f'{label} is not numeric: {values!r}') from exc
        if arr.shape != (self.nq,):
            raise InvalidCommandError(f'{label} has {arr.size} values, expected {self.nq} '
                                      f'({", ".join(self.robot.joint_names)})')
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            i = int(bad[0])
            raise InvalidCommandError(f'{label}[{i}] ({self.robot.joint_names[i]}) is '
                                      f'{float(arr[i])!r}: every value must be finite')
        return arr
