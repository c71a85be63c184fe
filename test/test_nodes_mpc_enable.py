"""mpc_node hands the arm over (~/enable false) and takes it back; ~/active_weights.

A real sim_node and a real mpc_node (started disabled, the expert's weights from a file) over
real DDS.
"""

from __future__ import annotations

import subprocess
import time

from moirl_msgs.msg import CostWeights
from moirl_ros import conversions
from moirl_ros.core.tasks import get_task
import numpy as np
import pytest
from ros_helpers import DISCOVERY_TIMEOUT_S
from std_srvs.srv import SetBool
from test_nodes_mpc import LATCHED, MPC_NODE, running_loop, SCENE_FILE

#: The window in which a disabled node must publish nothing, while it has scene, joint
#: states and weights (s; a 100 Hz node would publish ~100 commands in it).
QUIET_S = 1.0


@pytest.fixture(scope='module')
def expert():
    return get_task('kuka', scene=str(SCENE_FILE))


def stamp_s(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def test_an_invalid_enabled_exits_2_naming_it():
    done = subprocess.run([MPC_NODE, '--ros-args', '-p', 'enabled:=maybe'],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stdout + done.stderr
    assert 'parameter enabled must be true or false' in done.stderr, done.stderr


def test_disabled_publishes_nothing_enabled_commands_and_echoes_the_weights(tmp_path, expert):
    with running_loop(tmp_path, expert, mpc_args=('-p', 'enabled:=false')) as loop:
        probe = loop.probe
        active: list[CostWeights] = []
        active_sub = probe.node.create_subscription(CostWeights, '/mpc_node/active_weights',
                                                    active.append, LATCHED)
        enable = probe.node.create_client(SetBool, '/mpc_node/enable')

        def call(data: bool) -> SetBool.Response:
            loop.wait(enable.service_is_ready, 'the ~/enable service',
                      timeout=DISCOVERY_TIMEOUT_S)
            future = enable.call_async(SetBool.Request(data=data))
            loop.wait(future.done, '~/enable to answer', timeout=DISCOVERY_TIMEOUT_S)
            return future.result()

        def quiet(what: str) -> None:
            """No command and no plan for QUIET_S while the arm's states stream."""
            n_states = len(probe.states)
            n_commands, n_plans = len(probe.commands), len(probe.plans)
            deadline = time.monotonic() + QUIET_S
            while time.monotonic() < deadline:
                probe.spin()
            assert len(probe.states) > n_states + 10, 'sim_node stopped publishing'
            assert (len(probe.commands), len(probe.plans)) == (n_commands, n_plans), \
                f'{what}: {len(probe.commands) - n_commands} commands and ' \
                f'{len(probe.plans) - n_plans} plans\n{loop.logs()}'

        # Disabled from the start: scene, states and weights are there, and nothing goes out.
        loop.wait(lambda: loop.mpc_log_has('.yaml applied'), 'the weights to be applied',
                  timeout=DISCOVERY_TIMEOUT_S)
        loop.wait(lambda: active_sub.get_publisher_count() > 0, '~/active_weights to match',
                  timeout=DISCOVERY_TIMEOUT_S)
        quiet('disabled from the start')
        assert probe.commands == [] and active == []
        again = call(False)
        assert again.success and again.message == 'already disabled'

        # Enabled: commands and plans, and the weights acted on echoed once the first
        # command from a plan with them went out (the file's weights here).
        before = time.time()
        response = call(True)
        assert response.success, response.message
        assert response.message == ('enabled: the task restarts from the current state with '
                                    'the current weights')
        loop.wait(lambda: len(probe.commands) > 10 and probe.plans, 'commands after ~/enable',
                  timeout=DISCOVERY_TIMEOUT_S)
        loop.wait(lambda: active, 'the echo of the weights acted on',
                  timeout=DISCOVERY_TIMEOUT_S)
        echo = active[-1]
        assert echo.source == CostWeights.SOURCE_FILE and echo.version == 0
        assert dict(zip(echo.feature_names, echo.values)) == pytest.approx(
            dict(zip(expert.feature_names, map(float, expert.expert_weights))), rel=1e-12)
        # Stamped when the command went out: after ~/enable, before it was received here.
        assert before <= stamp_s(echo) <= time.time()

        # New weights: echoed with their values, version and take.
        names, w = list(expert.feature_names), 2.0 * np.asarray(expert.expert_weights, float)
        new = conversions.weights_to_msg(names, w, iteration=5, source=CostWeights.SOURCE_IRL,
                                         duration_s=expert.duration_s, version=7,
                                         demonstration_id='take-7')
        sent = time.time()
        probe.weights_pub.publish(new)
        loop.wait(lambda: active[-1].version == 7, 'the echo of the new weights',
                  timeout=DISCOVERY_TIMEOUT_S)
        echo = active[-1]
        assert list(echo.feature_names) == names and list(echo.values) == list(new.values)
        assert (echo.iteration, echo.source, echo.demonstration_id) == (
            5, CostWeights.SOURCE_IRL, 'take-7')
        assert echo.duration_s == pytest.approx(expert.duration_s)
        assert sent <= stamp_s(echo) <= time.time()
        print(f'new weights published -> first command from a plan with them: '
              f'{(stamp_s(echo) - sent) * 1e3:.1f} ms')
        # A late joiner gets the latest echo (latched).
        late: list[CostWeights] = []
        late_sub = probe.node.create_subscription(CostWeights, '/mpc_node/active_weights',
                                                  late.append, LATCHED)
        loop.wait(lambda: late, 'a late subscriber to get the echo',
                  timeout=DISCOVERY_TIMEOUT_S)
        assert late[0].version == 7 and stamp_s(late[0]) == stamp_s(echo)
        probe.node.destroy_subscription(late_sub)

        # Disabled: the arm is handed over, nothing goes out (after what was in flight).
        response = call(False)
        assert response.success
        assert response.message == 'disabled: no commands and no plans until ~/enable true'
        deadline = time.monotonic() + 0.2
        while time.monotonic() < deadline:
            probe.spin()
        quiet('after ~/enable false')

        # Enabled again: the task restarts from the current state, commands resume.
        n_commands = len(probe.commands)
        assert call(True).success
        loop.wait(lambda: len(probe.commands) > n_commands + 10, 'commands after re-enabling',
                  timeout=DISCOVERY_TIMEOUT_S)
        text = loop.mpc_log.read_text(errors='replace')
        # Planned again after re-enabling (more often if a stall of the machine restarted it).
        assert text.count('task planned from') >= 2, text
        assert 'task planned from' in text[text.rindex('~/enable: enabled'):], text
        assert all(np.isfinite(c.data).all() for _, c in probe.commands[n_commands:])
        assert len(active) == 2  # the same weights again are not new
        assert loop.mpc.poll() is None
