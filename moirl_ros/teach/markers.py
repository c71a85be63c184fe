"""/moirl/markers for RViz and Foxglove: the scene's boxes and goal, the plan, the last take."""

from __future__ import annotations

from geometry_msgs.msg import Point
import numpy as np
import pinocchio as pin
from visualization_msgs.msg import Marker, MarkerArray

__all__ = ['marker_array']

#: Namespaces of the markers, one per kind of thing drawn.
NAMESPACES = ('boxes', 'goal', 'plan', 'take')


def _colour(marker: Marker, r: float, g: float, b: float, a: float = 1.0) -> None:
    marker.color.r, marker.color.g, marker.color.b, marker.color.a = r, g, b, a


def _path(ns: str, points: np.ndarray, rgb, *, frame_id: str, stamp) -> Marker:
    marker = Marker(ns=ns, id=0, type=Marker.LINE_STRIP, action=Marker.ADD)
    marker.header.frame_id, marker.header.stamp = frame_id, stamp
    marker.pose.orientation.w = 1.0
    marker.scale.x = 0.008
    _colour(marker, *rgb)
    marker.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in points]
    return marker


def marker_array(scene, *, plan: np.ndarray | None, take: np.ndarray | None, frame_id: str,
                 stamp) -> MarkerArray:
    """Build the markers of a scene and two end-effector paths.

    Args:
        scene: a moirl_ros.conversions.SceneSpec, or None before the first scene.
        plan: (K, 3) end-effector positions of the latest plan, or None.
        take: (K, 3) end-effector positions of the last take, or None.
        frame_id: the frame of every position.
        stamp: builtin_interfaces/Time of the markers.

    Returns:
        A MarkerArray that first deletes every marker it published before (DELETEALL), so a
        removed box disappears.
    """
    clear = Marker(action=Marker.DELETEALL)
    clear.header.frame_id, clear.header.stamp = frame_id, stamp
    out = [clear]
    if scene is not None:
        for i, box in enumerate(scene.boxes):
            m = Marker(ns='boxes', id=i, type=Marker.CUBE, action=Marker.ADD, text=box.name)
            m.header.frame_id, m.header.stamp = frame_id, stamp
            m.pose.position.x, m.pose.position.y, m.pose.position.z = map(float, box.position)
            x, y, z, w = pin.Quaternion(box.rotation).coeffs()
            m.pose.orientation.x, m.pose.orientation.y = float(x), float(y)
            m.pose.orientation.z, m.pose.orientation.w = float(z), float(w)
            m.scale.x, m.scale.y, m.scale.z = map(float, 2.0 * box.half_extents)
            _colour(m, 0.8, 0.27, 0.24, 0.8)
            out.append(m)
        if scene.goal is not None:
            m = Marker(ns='goal', id=0, type=Marker.SPHERE, action=Marker.ADD)
            m.header.frame_id, m.header.stamp = frame_id, stamp
            m.pose.position.x, m.pose.position.y, m.pose.position.z = map(float, scene.goal)
            m.pose.orientation.w = 1.0
            m.scale.x = m.scale.y = m.scale.z = 0.04
            _colour(m, 0.12, 0.8, 0.3)
            out.append(m)
    for ns, points, rgb in (('plan', plan, (0.16, 0.67, 0.35)),
                            ('take', take, (0.9, 0.47, 0.12))):
        if points is not None and len(points) >= 2:
            out.append(_path(ns, points, rgb, frame_id=frame_id, stamp=stamp))
    return MarkerArray(markers=out)
