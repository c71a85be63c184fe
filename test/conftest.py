"""Test-run wide settings: DDS stays on loopback, and each run gets its own ROS_DOMAIN_ID.

Set before any test imports rclpy, and inherited by every node process a test starts.
"""

import os
import random

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_LOCALHOST_ONLY', None)  # deprecated in Jazzy; it would only warn
if 'MOIRL_TEST_DOMAIN_ID' in os.environ:
    os.environ['ROS_DOMAIN_ID'] = os.environ['MOIRL_TEST_DOMAIN_ID']
else:
    # 1..100 keeps clear of 0 (everyone's default) and of FastDDS' port limit (232).
    os.environ['ROS_DOMAIN_ID'] = str(random.SystemRandom().randint(1, 100))
os.environ.setdefault('MUJOCO_GL', 'egl')



def pytest_sessionstart(session):
    """Say the domain, even under -q: two runs that met (1 in 100 for two random picks) show
    it."""
    source = ('MOIRL_TEST_DOMAIN_ID' if 'MOIRL_TEST_DOMAIN_ID' in os.environ
              else 'random in 1-100; set MOIRL_TEST_DOMAIN_ID to choose')
    reporter = session.config.pluginmanager.get_plugin('terminalreporter')
    if reporter is not None:
        reporter.write_line(f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]} ({source})')
