"""Test-run wide settings: DDS stays on loopback, and each run gets a ROS_DOMAIN_ID of its own.

Set before any test imports rclpy, and inherited by every node process a test starts. The
domain is MOIRL_TEST_DOMAIN_ID if set, else one reserved for the run (moirl_ros.ros_domain:
no other run on this machine that reserves one gets it); ROS_DOMAIN_ID itself is not used.
"""

import os

from moirl_ros.ros_domain import local_domain

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
_DOMAIN = local_domain(os.environ.get('MOIRL_TEST_DOMAIN_ID'))
_DOMAIN.__enter__()                     # held until pytest_unconfigure
os.environ.setdefault('MUJOCO_GL', 'egl')


def pytest_sessionstart(session):
    """Say the domain, even under -q (a run that met nodes in it shows where)."""
    source = ('MOIRL_TEST_DOMAIN_ID' if os.environ.get('MOIRL_TEST_DOMAIN_ID')
              else 'reserved for this run; set MOIRL_TEST_DOMAIN_ID to choose')
    reporter = session.config.pluginmanager.get_plugin('terminalreporter')
    if reporter is not None:
        reporter.write_line(f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]} ({source})')


def pytest_unconfigure(config):  # noqa: ARG001
    _DOMAIN.__exit__(None, None, None)
