"""moirl_ros.nodes: parameters read as their defaults' types and checked; the rejection log.

Parameters are checked by function and by process.
"""

from pathlib import Path

from moirl_ros.core.errors import InvalidOptionsError
from moirl_ros.core.irl.moirl import MoIrlOptions
from moirl_ros.nodes.parameters import parameter_error, typed_value
import pytest


@pytest.mark.parametrize('default, value, expected', [
    (100.0, 100, 100.0), (100.0, 2.5, 2.5), (20, 7, 7), (True, False, False),
    ('kuka', 'pm1', 'pm1'), (None, [0.1, 2], [0.1, 2]), ([0.0], [1, 2], [1, 2]),
])
def test_values_of_the_default_type_are_taken(default, value, expected):
    got = typed_value('p', default, value)
    assert got == expected and type(got) is type(expected)


@pytest.mark.parametrize('default, value, words', [
    (100.0, True, 'must be a number, got True'), (100.0, 'fast', 'must be a number'),
    (20, 2.5, 'must be an integer, got 2.5'), (20, False, 'must be an integer'),
    (True, 1, 'must be true or false, got 1'), ('kuka', 3, 'must be a string, got 3'),
])
def test_other_types_are_refused_naming_the_parameter(default, value, words):
    with pytest.raises(InvalidOptionsError, match=f'parameter p {words}'):
        typed_value('p', default, value)


def test_an_option_error_is_reworded_for_its_parameter():
    with pytest.raises(InvalidOptionsError) as info:
        MoIrlOptions(max_trials=0)
    error = parameter_error(info.value, prefix='moirl.')
    assert str(error) == 'parameter moirl.max_trials must be >= 1, got 0'
    assert error.option == 'moirl.max_trials'
    other = InvalidOptionsError('unknown algorithm')
    assert parameter_error(other) is other


def test_bad_ros_arguments_and_topic_names_exit_2_in_one_line(tmp_path):
    """By process: rcl's and rclpy's own errors are named without a traceback."""
    import os
    import subprocess
    import sys
    import yaml
    bin_dir = os.path.dirname(sys.executable)
    config = Path(__file__).resolve().parent.parent / 'config'
    in_base = yaml.safe_load((config / 'kuka.yaml').read_text())
    in_base['boxes'][0]['position'] = [0.0, 0.0, 0.1]
    (tmp_path / 'in_base.yaml').write_text(yaml.safe_dump(in_base))
    # Without a goal sim_node simulates the robot among the boxes: the same checks but the
    # goal's.
    (tmp_path / 'no_goal.yaml').write_text(yaml.safe_dump(
        {k: v for k, v in in_base.items() if k not in ('goal', 'expert_weights')}))
    cases = [
        (['sim_node', '--ros-args', '-p', f'scene_file:={tmp_path / "in_base.yaml"}'],
         f'sim_node: invalid parameters: scene_file {tmp_path / "in_base.yaml"}: obstacle '
         "'pillar' at [0.0, 0.0, 0.1] is inside the robot base (iiwa_link_0, iiwa_link_1)\n"),
        (['sim_node', '--ros-args', '-p', f'scene_file:={tmp_path / "no_goal.yaml"}'],
         f'sim_node: invalid parameters: scene_file {tmp_path / "no_goal.yaml"}: obstacle '
         "'pillar' at [0.0, 0.0, 0.1] is inside the robot base (iiwa_link_0, iiwa_link_1)\n"),
        (['sim_node', '--ros-args', '-p', 'timestep:=0.003', '-p', 'lockstep:=true'],
         'sim_node: invalid parameters: parameter lockstep_period (lockstep is true): control '
         'period 0.01 s is not a whole multiple of the physics timestep 0.003 s'),
        (['sim_node', '--ros-args', '--params-file', str(tmp_path / 'missing.yaml')],
         "sim_node: invalid ROS arguments: Failed to parse ROS arguments: Couldn't parse "
         'params file'),
        (['demo_recorder', '--ros-args', '-p', 'joint_states_topic:=/1bad'],
         'demo_recorder: invalid parameters: parameter joint_states_topic must be a topic '
         "name, got '/1bad': topic name token must not start with a number"),
        (['irl_node', '--ros-args', '-p', 'demonstration_topic:=bad topic'],
         'irl_node: invalid parameters: parameter demonstration_topic must be a topic name, '
         "got 'bad topic': topic name must not contain characters other than"),
        (['mpc_node', '--ros-args', '-p', 'command_topic:=a b'],
         'mpc_node: invalid parameters: parameter command_topic must be a topic name, got '
         "'a b'"),
        (['sim_node', '--ros-args', '-p', 'lockstep_period:=-1.0'],
         'sim_node: invalid parameters: parameter lockstep_period must be a positive number, '
         'got -1.0\n'),
        (['irl_node', '--ros-args', '-p', 'seed:=-1'],
         'irl_node: invalid parameters: parameter seed must be >= 0, got -1\n'),
        (['irl_node', '--ros-args', '-p', 'min_knots:=1'],
         'irl_node: invalid parameters: parameter min_knots must be >= 3, got 1\n'),
        (['irl_node', '--ros-args', '-p', 'moirl.max_trials:=0'],
         'irl_node: invalid parameters: parameter moirl.max_trials must be >= 1, got 0\n'),
        # The option's None is written '' as a parameter.
        (['irl_node', '--ros-args', '-p', 'moirl.unidentified_prior:=bogus'],
         "irl_node: invalid parameters: parameter moirl.unidentified_prior must be '' (unset) "
         "or 'family_max', got 'bogus'\n"),
        # One topic name with two message types: rclpy's own error names no parameter.
        (['mpc_node', '--ros-args', '-p', 'command_topic:=/moirl/scene'],
         'mpc_node: invalid parameters: parameter command_topic names /moirl/scene, this '
         "node's moirl_msgs/Scene topic: it must name a std_msgs/Float64MultiArray topic"),
        (['mpc_node', '--ros-args', '-r', '__ns:=/arm', '-p', 'joint_states_topic:=scene',
          '-r', 'scene:=/moirl/scene'],
         "parameter joint_states_topic names /moirl/scene, this node's moirl_msgs/Scene"),
        (['mpc_node', '--ros-args', '-p', 'joint_states_topic:=/moirl/demonstration'],
         'mpc_node: invalid parameters: parameters joint_states_topic and demonstration_topic '
         'both name /moirl/demonstration: the one a sensor_msgs/JointState topic, the other a '
         'moirl_msgs/Demonstration topic'),
        (['mpc_node', '--ros-args', '-p', 'listen_weights:=false'],
         'mpc_node: invalid parameters: parameter listen_weights is false and weights_file is '
         'empty: mpc_node would have no cost to plan with'),
        (['irl_node', '--ros-args', '-p', 'demonstration_topic:=/moirl/weights'],
         'irl_node: invalid parameters: parameter demonstration_topic names /moirl/weights, '
         "this node's moirl_msgs/CostWeights topic"),
        (['mpc_node', '--ros-args', '-p', 'use_sim_time:=true', '-p',
          'joint_states_topic:=/clock'],
         "mpc_node: invalid parameters: parameter joint_states_topic names /clock, this node's "
         'rosgraph_msgs/Clock topic'),
        (['irl_node', '--ros-args', '-p', 'moirl.cost_gap_tol:=.nan'],
         'irl_node: invalid parameters: parameter moirl.cost_gap_tol must be a finite number '
         '(>= 0; a value <= 0 unsets it), got nan'),
        (['demo_recorder', '--ros-args', '-p', 'joint_states_topic:=/rosout'],
         'demo_recorder: invalid parameters: parameter joint_states_topic names /rosout, this '
         "node's rcl_interfaces/Log topic"),
    ]
    runs = [subprocess.Popen([os.path.join(bin_dir, argv[0]), *argv[1:]],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for argv, _ in cases]
    for proc, (argv, words) in zip(runs, cases):
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 2, (argv, err)
        assert words in err and 'Traceback' not in err, (argv, err)


def test_a_timestep_that_does_not_divide_the_lockstep_period_runs_without_lockstep(tmp_path):
    """lockstep_period matters in lockstep only: any timestep runs without it."""
    import os
    import sys
    from ros_helpers import process, wait_for
    log = tmp_path / 'sim.log'
    argv = [os.path.join(os.path.dirname(sys.executable), 'sim_node'), '--ros-args',
            '-p', 'timestep:=0.003']
    with process(argv, log_path=log) as proc:
        wait_for(lambda: 'Hz physics' in log.read_text(), timeout=60,
                 what="sim_node's start line")
        assert proc.poll() is None, log.read_text()
    assert ', 333 Hz physics' in log.read_text(), log.read_text()


def test_a_parameter_the_node_does_not_have_is_warned_about_and_the_node_runs(tmp_path):
    """A parameter the node does not have is warned about, and the node runs.

    rclpy ignores an undeclared parameter without a word; the node names it, with the closest
    one it has, and starts as usual.
    """
    import os
    import sys
    from ros_helpers import process, wait_for
    log = tmp_path / 'recorder.log'
    argv = [os.path.join(os.path.dirname(sys.executable), 'demo_recorder'), '--ros-args',
            '-p', 'min_sample:=5', '-p', 'zzz_unrelated:=1']
    with process(argv, log_path=log) as proc:
        wait_for(lambda: 'zzz_unrelated' in log.read_text(), timeout=60,
                 what='the warning about zzz_unrelated')
        assert proc.poll() is None, log.read_text()
    text = log.read_text()
    assert ('parameter min_sample is not a parameter of demo_recorder: ignored (did you mean '
            'min_samples?)') in text, text
    assert 'parameter zzz_unrelated is not a parameter of demo_recorder: ignored\n' in text, text
    assert proc.returncode == 0 and 'Traceback' not in text, text


def test_rejections_are_logged_once_a_period_per_kind_with_what_went_unlogged():
    from moirl_ros.nodes.rejections import RejectionLog
    lines, now = [], [0.0]
    log = RejectionLog(lines.append, what='JointState', period_s=1.0, clock=lambda: now[0])
    log.reject('knot 5 is NaN')
    log.reject('knot 9 is NaN')                      # the same kind, within the period
    log.reject('7 names but 6 position values')      # another kind: logged at once
    now[0] = 1.5
    log.reject('knot 2 is NaN')
    log.reject('effort too short', kind='length')
    assert lines == [
        'rejected JointState (1 rejected so far): knot 5 is NaN',
        'rejected JointState (3 rejected so far): 7 names but 6 position values',
        'rejected JointState (4 rejected so far, 1 similar not logged): knot 2 is NaN',
        'rejected JointState (5 rejected so far): effort too short']
    assert log.count == 5
