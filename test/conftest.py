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


def pytest_configure(config):
    config.addinivalue_line(
        'markers', 'realtime: runs nodes that must keep up with the wall clock; a failure is '
                   'run once more (docs/development.md#tests-that-run-in-real-time)')


def pytest_runtest_protocol(item, nextitem):
    """Run a ``realtime`` test once more when it fails; report the last attempt.

    A stall of the shared 2-core machine itself (sim_node falling 0.4 s behind the wall
    clock, mpc_node 0.18 s late beside it) adds to the stall such a test makes on purpose;
    the second attempt's verdict is the one reported, and the first failure is said.
    """
    if item.get_closest_marker('realtime') is None:
        return None
    from _pytest.runner import runtestprotocol
    item.ihook.pytest_runtest_logstart(nodeid=item.nodeid, location=item.location)
    reports = runtestprotocol(item, nextitem=nextitem, log=False)
    if any(r.failed for r in reports):
        reporter = item.config.pluginmanager.get_plugin('terminalreporter')
        if reporter is not None:
            reporter.write_line(f'\n{item.nodeid} failed once; running it again (realtime)')
        item._initrequest()                     # fresh fixtures for the second attempt
        reports = runtestprotocol(item, nextitem=nextitem, log=False)
    for report in reports:
        item.ihook.pytest_runtest_logreport(report=report)
    item.ihook.pytest_runtest_logfinish(nodeid=item.nodeid, location=item.location)
    return True
