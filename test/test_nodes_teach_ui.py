"""teach_ui as a real process: its parameters, the port, the services without a browser."""

from __future__ import annotations

import socket
import subprocess

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from ros_helpers import DISCOVERY_TIMEOUT_S, process, python_module, wait_for
from std_srvs.srv import Trigger

TEACH_UI = 'moirl_ros.nodes.teach_ui'


def run(*params: str) -> subprocess.CompletedProcess:
    argv = python_module(TEACH_UI, '--ros-args', *(a for p in params for a in ('-p', p)))
    return subprocess.run(argv, capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize('param, message', [
    ('port:=70000', 'parameter port must be a TCP port, 1-65535 (0: any free one), got 70000'),
    ('page_rate:=0.0', 'parameter page_rate must be a positive number, got 0.0'),
    ('host:=198.18.0.77', 'parameters host/port: cannot serve http://198.18.0.77:'),
    ('recorder:=not a node', 'parameter recorder'),
])
def test_a_bad_parameter_exits_2_naming_it(param, message):
    done = run(param, 'port:=0') if not param.startswith('port') else run(param)
    assert done.returncode == 2, done.stdout + done.stderr
    assert message in done.stderr + done.stdout


def test_a_port_in_use_is_refused_not_moved():
    with socket.socket() as held:
        held.bind(('127.0.0.1', 0))
        held.listen()
        port = held.getsockname()[1]
        done = run(f'port:={port}')
    assert done.returncode == 2, done.stdout + done.stderr
    assert (f'cannot serve http://127.0.0.1:{port}: Address already in use'
            in done.stderr + done.stdout)


def test_the_cycle_runs_without_a_browser(tmp_path):
    """The buttons as services: refused with the reason when the cycle does not allow them."""
    log = tmp_path / 'teach_ui.log'
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('teach_ui_test', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        with process(python_module(TEACH_UI, '--ros-args', '-p', 'port:=0'), log_path=log):
            def call(name):
                client = node.create_client(Trigger, f'/teach_ui/{name}')
                wait_for(client.service_is_ready, timeout=DISCOVERY_TIMEOUT_S,
                         what=f'/teach_ui/{name}', spin=lambda: executor.spin_once(0.05))
                future = client.call_async(Trigger.Request())
                wait_for(future.done, timeout=DISCOVERY_TIMEOUT_S, what=f'{name} answered',
                         spin=lambda: executor.spin_once(0.05))
                return future.result()

            assert not call('stop').success            # nothing recorded
            assert call('stop').message == 'not recording: Record first'
            assert not call('release').success         # no correction
            answer = call('record')
            assert answer.success, answer.message
            assert not call('execute').success         # a take in progress
            assert call('stop').success
        text = log.read_text()
        # The other nodes are not running: each request says so instead of waiting.
        assert '/demo_recorder/start is not available: is the node running?' in text, text
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
