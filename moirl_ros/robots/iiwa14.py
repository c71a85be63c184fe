"""The Kuka LBR iiwa 14 R820 as the project owns it: one table, two generated models.

The table holds public kinematic data (joint offsets, axes, limits) and approximate inertial
data. Every joint frame has the world orientation at q = 0 (the arm stands straight up), the
joint axes alternate z / y, and each link's body frame coincides with its joint frame. From
this one table :func:`urdf` writes the URDF that Pinocchio reads and :func:`mjcf` writes the
MuJoCo MJCF (torque actuators, ``ctrlrange`` = effort limits), so kinematics and dynamics agree
between the two by construction (see test/test_robots.py).

Nothing here downloads anything.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from xml.sax.saxutils import quoteattr

import numpy as np

NAME = 'iiwa14'
BASE_LINK = 'iiwa_link_0'
EE_FRAME = 'iiwa_link_ee'
#: Joint-7 flange to tool flange along z (m).
FLANGE_OFFSET = 0.045


@dataclass(frozen=True)
class LinkSpec:
    """One revolute joint and the link it moves.

    Attributes:
        joint: joint name.
        link: name of the child link (body) of the joint.
        offset: (3,) joint origin in the parent link frame (m).
        axis: (3,) unit rotation axis in the joint frame.
        limit_deg: symmetric position limit (deg).
        velocity_deg: velocity limit (deg/s).
        effort: torque limit (N m); also the actuator's ctrlrange.
        mass: link mass (kg), approximate.
        com: (3,) centre of mass in the link frame (m), approximate.
        inertia: (3,) principal moments about the COM, axes of the link frame (kg m^2).
        capsule_radius: radius of the collision capsule around the link (m).
        capsule_length: segment length of the capsule, from the joint origin along +z (m).
    """

    joint: str
    link: str
    offset: tuple[float, float, float]
    axis: tuple[float, float, float]
    limit_deg: float
    velocity_deg: float
    effort: float
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float]
    capsule_radius: float
    capsule_length: float


_Z = (0.0, 0.0, 1.0)
_Y = (0.0, 1.0, 0.0)

#: Fixed base link (the pedestal flange up to joint 1): mass, COM, inertia, capsule.
BASE_INERTIAL = {'mass': 5.0, 'com': (-0.1, 0.0, 0.07), 'inertia': (0.05, 0.06, 0.03)}
BASE_CAPSULE = {'radius': 0.11, 'length': 0.1575}

# Offsets: iiwa14 R820 datasheet (0.1575, 0.2025, 0.2045, 0.2155, 0.1845, 0.2155, 0.081, and
# the 0.045 m flange). Limits: datasheet. Masses and inertias: rounded values of the same
# order as the public iiwa14 URDFs, expressed in this table's frames. A capsule covers its link
# from the joint origin to the next joint origin (to the tool flange for link 7).
LINKS: tuple[LinkSpec, ...] = (
    LinkSpec('iiwa_joint_1', 'iiwa_link_1', (0.0, 0.0, 0.1575), _Z, 170.0, 85.0, 320.0,
             4.0, (0.0, -0.03, 0.12), (0.1, 0.09, 0.02), 0.080, 0.2025),
    LinkSpec('iiwa_joint_2', 'iiwa_link_2', (0.0, 0.0, 0.2025), _Y, 120.0, 85.0, 320.0,
             4.0, (0.0003, 0.03, 0.08), (0.05, 0.044, 0.018), 0.080, 0.2045),
    LinkSpec('iiwa_joint_3', 'iiwa_link_3', (0.0, 0.0, 0.2045), _Z, 170.0, 100.0, 176.0,
             3.0, (0.0, 0.03, 0.13), (0.08, 0.075, 0.01), 0.070, 0.2155),
    LinkSpec('iiwa_joint_4', 'iiwa_link_4', (0.0, 0.0, 0.2155), _Y, 120.0, 75.0, 176.0,
             2.7, (0.0, -0.034, 0.067), (0.03, 0.029, 0.01), 0.070, 0.1845),
    LinkSpec('iiwa_joint_5', 'iiwa_link_5', (0.0, 0.0, 0.1845), _Z, 170.0, 130.0, 110.0,
             1.7, (0.0001, 0.021, 0.076), (0.02, 0.018, 0.005), 0.060, 0.2155),
    LinkSpec('iiwa_joint_6', 'iiwa_link_6', (0.0, 0.0, 0.2155), _Y, 120.0, 135.0, 40.0,
             1.8, (0.0, 0.0006, 0.0004), (0.005, 0.0036, 0.0047), 0.060, 0.081),
    LinkSpec('iiwa_joint_7', 'iiwa_link_7', (0.0, 0.0, 0.081), _Z, 175.0, 135.0, 40.0,
             0.3, (0.0, 0.0, 0.02), (0.001, 0.001, 0.001), 0.050, FLANGE_OFFSET),
)

#: A bent, collision-free configuration well inside the limits (rad).
Q_HOME = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.9, 0.0])


def joint_names() -> tuple[str, ...]:
    """Names of the 7 actuated joints, base to tip."""
    return tuple(spec.joint for spec in LINKS)


def _vec(values) -> str:
    return ' '.join(repr(float(v)) for v in values)


def urdf() -> str:
    """Return the URDF of the arm, for Pinocchio (``pin.buildModelFromXML``) and ROS tools.

    Collision geometry is written as cylinders (urdfdom drops ``<capsule>``); the project's
    capsules come from :func:`capsule_specs`, not from this file.

    Returns:
        The URDF document.
    """
    out = ['<?xml version="1.0"?>', f'<robot name={quoteattr(NAME)}>']

    def link(name, mass, com, inertia, radius, length):
        out.append(f'  <link name={quoteattr(name)}>')
        out.append('    <inertial>')
        out.append(f'      <origin xyz="{_vec(com)}" rpy="0 0 0"/>')
        out.append(f'      <mass value="{float(mass)!r}"/>')
        ixx, iyy, izz = inertia
        out.append(f'      <inertia ixx="{ixx!r}" ixy="0" ixz="0" iyy="{iyy!r}" iyz="0" '
                   f'izz="{izz!r}"/>')
        out.append('    </inertial>')
        if radius is not None:
            out.append('    <collision>')
            out.append(f'      <origin xyz="0 0 {length / 2.0!r}" rpy="0 0 0"/>')
            out.append(f'      <geometry><cylinder radius="{radius!r}" length="{length!r}"/>'
                       '</geometry>')
            out.append('    </collision>')
        out.append('  </link>')

    link(BASE_LINK, BASE_INERTIAL['mass'], BASE_INERTIAL['com'], BASE_INERTIAL['inertia'],
         BASE_CAPSULE['radius'], BASE_CAPSULE['length'])
    parent = BASE_LINK
    for spec in LINKS:
        link(spec.link, spec.mass, spec.com, spec.inertia, spec.capsule_radius,
             spec.capsule_length)
        lim = math.radians(spec.limit_deg)
        out.append(f'  <joint name={quoteattr(spec.joint)} type="revolute">')
        out.append(f'    <parent link={quoteattr(parent)}/>')
        out.append(f'    <child link={quoteattr(spec.link)}/>')
        out.append(f'    <origin xyz="{_vec(spec.offset)}" rpy="0 0 0"/>')
        out.append(f'    <axis xyz="{_vec(spec.axis)}"/>')
        out.append(f'    <limit lower="{-lim!r}" upper="{lim!r}" effort="{spec.effort!r}" '
                   f'velocity="{math.radians(spec.velocity_deg)!r}"/>')
        out.append('  </joint>')
        parent = spec.link
    # The tool flange as a massless link on a fixed joint: Pinocchio makes it a frame.
    out.append(f'  <link name={quoteattr(EE_FRAME)}/>')
    out.append('  <joint name="iiwa_joint_ee" type="fixed">')
    out.append(f'    <parent link={quoteattr(parent)}/>')
    out.append(f'    <child link={quoteattr(EE_FRAME)}/>')
    out.append(f'    <origin xyz="0 0 {FLANGE_OFFSET!r}" rpy="0 0 0"/>')
    out.append('  </joint>')
    out.append('</robot>')
    return '\n'.join(out) + '\n'


def mjcf(*, timestep: float = 0.001, contacts: bool = True) -> str:
    """Return the MJCF of the arm on a floor: hinge joints, torque motors, capsules, an EE site.

    MuJoCo's passive terms are all zero (no armature, damping or friction loss) so that its
    ``qM`` and ``qfrc_bias`` equal Pinocchio's ``crba`` and ``rnea(q, v, 0)``.

    Args:
        timestep: simulation step (s).
        contacts: if True the link capsules collide with obstacle boxes added by
            :func:`moirl_ros.robots.mjcf.add_scene` (never with each other or the floor).

    Returns:
        The MJCF document; bodies are named like the URDF links, joints and actuators like the
        URDF joints, the tool flange is the site ``iiwa_link_ee``.
    """
    # contype 1 / conaffinity 0 on the robot, 0 / 1 on obstacles: robot-obstacle pairs only.
    robot_contact = 'contype="1" conaffinity="0"' if contacts else 'contype="0" conaffinity="0"'
    out = [f'<mujoco model={quoteattr(NAME)}>',
           '  <compiler angle="radian" autolimits="true"/>',
           f'  <option timestep="{float(timestep)!r}" gravity="0 0 -9.81"/>',
           '  <visual><global offwidth="1280" offheight="960"/></visual>',
           '  <default>',
           '    <joint armature="0" damping="0" frictionloss="0"/>',
           f'    <geom {robot_contact} rgba="1.0 0.5 0.0 1"/>',
           '  </default>',
           '  <asset>',
           '    <texture name="grid" type="2d" builtin="checker" width="256" height="256" '
           'rgb1=".2 .3 .4" rgb2=".3 .4 .5"/>',
           '    <material name="grid" texture="grid" texrepeat="4 4" reflectance="0.1"/>',
           '  </asset>',
           '  <worldbody>',
           '    <light name="top" pos="0 0 3" dir="0 0 -1" directional="true"/>',
           '    <geom name="floor" type="plane" size="3 3 0.05" material="grid" '
           'contype="0" conaffinity="0"/>']

    def inertial(mass, com, inertia, indent):
        return (f'{indent}<inertial pos="{_vec(com)}" mass="{float(mass)!r}" '
                f'diaginertia="{_vec(inertia)}"/>')

    def capsule(name, radius, length, indent):
        return (f'{indent}<geom name={quoteattr(name)} type="capsule" '
                f'fromto="0 0 0 0 0 {float(length)!r}" size="{float(radius)!r}"/>')

    out.append(f'    <body name={quoteattr(BASE_LINK)} pos="0 0 0">')
    out.append(inertial(BASE_INERTIAL['mass'], BASE_INERTIAL['com'], BASE_INERTIAL['inertia'],
                        '      '))
    out.append(capsule(BASE_LINK + '_capsule', BASE_CAPSULE['radius'], BASE_CAPSULE['length'],
                       '      '))
    depth = 3
    for spec in LINKS:
        ind = '  ' * depth
        out.append(f'{ind}<body name={quoteattr(spec.link)} pos="{_vec(spec.offset)}">')
        lim = math.radians(spec.limit_deg)
        out.append(f'{ind}  <joint name={quoteattr(spec.joint)} type="hinge" '
                   f'axis="{_vec(spec.axis)}" range="{-lim!r} {lim!r}"/>')
        out.append(inertial(spec.mass, spec.com, spec.inertia, ind + '  '))
        out.append(capsule(spec.link + '_capsule', spec.capsule_radius, spec.capsule_length,
                           ind + '  '))
        depth += 1
    ind = '  ' * depth
    out.append(f'{ind}<site name={quoteattr(EE_FRAME)} pos="0 0 {FLANGE_OFFSET!r}" '
               'size="0.01" rgba="0 1 0 1"/>')
    for d in range(depth - 1, 1, -1):
        out.append('  ' * d + '</body>')
    out.append('  </worldbody>')
    out.append('  <actuator>')
    for spec in LINKS:
        out.append(f'    <motor name={quoteattr(spec.joint)} joint={quoteattr(spec.joint)} '
                   f'gear="1" ctrlrange="{-spec.effort!r} {spec.effort!r}"/>')
    out.append('  </actuator>')
    out.append('</mujoco>')
    return '\n'.join(out) + '\n'
