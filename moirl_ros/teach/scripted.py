"""A scripted teacher: drags the handle along a path, as a person would on the page.

The tests and bench/bench_teach.py teach with it; so can a user without a mouse
(docs/teaching.md#a-scripted-teacher).
"""

from __future__ import annotations

from collections.abc import Callable
import time

import numpy as np
import pinocchio as pin

__all__ = ['drag', 'expert_handle_path']


def expert_handle_path(task, *, duration_s: float
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the end-effector path of the task's expert motion, to drag the handle along.

    Args:
        task: an arm task with expert weights (moirl_ros.core.tasks.get_task('kuka')).
        duration_s: how long the drag takes (s); a person is slower than the optimal motion.

    Returns:
        times (K,) from 0 to ``duration_s``, positions (K, 3) of the end effector (m) and its
        orientations (K, 4) as quaternions (w, x, y, z): the handle's pose.
    """
    traj = task.demonstration()
    robot = task.robot
    data = pin.Data(robot.model)
    points, wxyz = [], []
    for x in traj.xs:
        pin.framesForwardKinematics(robot.model, data, x[:robot.nq])
        pose = data.oMf[robot.ee_frame_id]
        qx, qy, qz, qw = pin.Quaternion(pose.rotation).coeffs()
        points.append(pose.translation.copy())
        wxyz.append([qw, qx, qy, qz])
    return np.linspace(0.0, duration_s, len(points)), np.array(points), np.array(wxyz)


def drag(publish: Callable[[np.ndarray, np.ndarray | None], None], times: np.ndarray,
         points: np.ndarray, orientations: np.ndarray | None = None, *, rate_hz: float = 60.0,
         hold_s: float = 0.5, sleep: Callable[[float], None] = time.sleep) -> None:
    """Move the handle along ``points`` (K, 3) at ``times`` (K,), then hold it at the end.

    Args:
        publish: sends one handle position (3,) and orientation (4,) (w, x, y, z) or None
            (e.g. to /moirl/handle).
        times: (K,) increasing, s from the start of the drag.
        points: (K, 3) handle positions (m).
        orientations: (K, 4) handle orientations (w, x, y, z), or None: position only.
        rate_hz: how often a position is sent (a browser sends its drags at about 60 Hz).
        hold_s: how long the last position is held, so the arm comes to rest there.
        sleep: waits (s); the wall clock by default.
    """
    t0 = time.monotonic()
    end = float(times[-1]) + hold_s
    while True:
        t = time.monotonic() - t0
        if t > end:
            break
        t = min(t, times[-1])
        position = np.array([np.interp(t, times, points[:, i]) for i in range(3)])
        wxyz = None
        if orientations is not None:   # the nearest knot's: the knots are 10 ms apart
            wxyz = orientations[int(np.argmin(np.abs(times - t)))]
        publish(position, wxyz)
        sleep(1.0 / rate_hz)
