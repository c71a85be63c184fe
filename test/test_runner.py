"""The nodes' shared main() (moirl_ros.nodes.runner), each case a real rclpy process.

A node that refuses its parameters in ``__init__`` is destroyed before rclpy shuts down (it
used to be left to interpreter exit, after the context: once such an mpc_node hung there for
minutes, deadlocked in Fast DDS's participant teardown). A teardown that hangs ends at the
deadline, and SIGTERM ends it at once; a second SIGINT does not cut a teardown short.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time

from ros_helpers import DISCOVERY_TIMEOUT_S

SCRIPT = textwrap.dedent("""
    import argparse, os, sys, time
    import rclpy
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from std_msgs.msg import String
    from moirl_ros.core.errors import MoirlError
    from moirl_ros.nodes.runner import run_node

    CASE, TIMEOUT = sys.argv[1], float(sys.argv[2])
    RELEASE = sys.argv[3] if len(sys.argv) > 3 else ''   # 'slow': built once this file exists

    class Probe(Node):
        instance = None

        def __new__(cls):
            cls.instance = super().__new__(cls)
            return cls.instance

        def __init__(self):
            overrides = ([Parameter('use_sim_time', Parameter.Type.INTEGER, 5)]
                         if CASE == 'bad_time' else [])   # fails inside rclpy's Node.__init__
            super().__init__('runner_probe', parameter_overrides=overrides)
            self.create_publisher(String, 'runner_probe', 1)
            if CASE == 'refuses':
                raise MoirlError('parameter x must be > 0, got -1')
            if CASE == 'slow':
                # Until the test releases it (at most 30 s): no timing assumption on a busy
                # machine about when its signals land.
                print('constructing', flush=True)
                deadline = time.monotonic() + 30.0
                while not os.path.exists(RELEASE) and time.monotonic() < deadline:
                    time.sleep(0.01)
            print('spinning', flush=True)

        def destroy_node(self):
            print('destroy_node', flush=True)
            if CASE == 'hangs':
                time.sleep(60)
            super().destroy_node()

        def destroy_publisher(self, publisher):
            # Node.destroy_node frees each publisher: the half-built node's is freed too.
            print(f'publisher destroyed with rclpy.ok() {rclpy.ok()}', flush=True)
            return super().destroy_publisher(publisher)

    status = run_node(Probe, argparse.ArgumentParser(prog='runner_probe'), ['runner_probe'],
                      teardown_timeout_s=TIMEOUT)
    print(f'rcl node pointer after the teardown {Probe.instance.handle.pointer}', flush=True)
    sys.exit(status)
""")


def start(case: str, teardown_timeout_s: float, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, '-c', SCRIPT, case, str(teardown_timeout_s),
                             *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_line(proc: subprocess.Popen, text: str) -> None:
    line = proc.stdout.readline()
    assert text in line, (line, proc.stderr.read() if proc.poll() is not None else '')


def test_a_node_refusing_its_parameters_is_destroyed_before_rclpy_shuts_down():
    out, err = start('refuses', 10.0).communicate(timeout=DISCOVERY_TIMEOUT_S + 30)
    assert 'runner_probe: invalid parameters: parameter x must be > 0, got -1' in err, err
    # rclpy's teardown (its own publisher, /parameter_events, then the probe's), not the
    # override, which may need what a failed __init__ did not make.
    assert out.splitlines() == ['publisher destroyed with rclpy.ok() True'] * 2 + [
        'rcl node pointer after the teardown 0'], (out, err)


def test_a_node_failing_inside_rclpys_node_init_has_its_rcl_node_destroyed():
    proc = start('bad_time', 10.0)
    out, err = proc.communicate(timeout=DISCOVERY_TIMEOUT_S + 30)
    assert proc.returncode == 2, err
    assert 'runner_probe: invalid parameters:' in err and 'use_sim_time' in err, err
    assert out.splitlines()[-1] == 'rcl node pointer after the teardown 0', (out, err)


def test_a_teardown_that_hangs_ends_at_the_deadline():
    proc = start('hangs', 1.0)
    wait_line(proc, 'spinning')
    proc.send_signal(signal.SIGINT)
    wait_line(proc, 'destroy_node')
    t0 = time.monotonic()
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 1, err
    assert 'Timeout (0:00:01)!' in err and 'destroy_node' in err, err
    assert time.monotonic() - t0 < 10


def test_a_second_sigint_is_ignored_and_sigterm_ends_a_teardown_that_hangs():
    proc = start('hangs', 60.0)
    wait_line(proc, 'spinning')
    proc.send_signal(signal.SIGINT)      # the first stops spinning (our handler)
    wait_line(proc, 'destroy_node')
    proc.send_signal(signal.SIGINT)      # ignored: ros2 launch sends one after the terminal's
    time.sleep(0.5)
    assert proc.poll() is None
    proc.send_signal(signal.SIGTERM)     # launch's next step has its default effect
    proc.communicate(timeout=10)
    assert proc.returncode == -signal.SIGTERM


def test_ctrl_c_while_the_node_is_built_stops_it_once_built_and_destroys_all_of_it(tmp_path):
    release = tmp_path / 'release'
    proc = start('slow', 10.0, str(release))
    wait_line(proc, 'constructing')
    proc.send_signal(signal.SIGINT)
    time.sleep(0.2)                      # the signal lands during the construction
    release.touch()
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert out.splitlines()[:2] == ['spinning', 'destroy_node'], (out, err)


def test_a_second_ctrl_c_while_the_node_is_built_ends_it_at_once(tmp_path):
    proc = start('slow', 10.0, str(tmp_path / 'never'))
    wait_line(proc, 'constructing')
    proc.send_signal(signal.SIGINT)
    time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert 'spinning' not in out and 'destroy_node' not in out, (out, err)
    assert out.splitlines()[-1] == 'rcl node pointer after the teardown 0', (out, err)
