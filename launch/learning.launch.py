"""The learning side of the teaching loop: demo_recorder and irl_node.

They stay up while the arm is taught and while it executes, as in ``make demo``: the
recorder turns a taught motion into a Demonstration (latched, it also guides the learner
MPC's first plan), irl_node learns the cost weights from it.

    ros2 launch moirl_ros learning.launch.py [robot:=iiwa14] [task:=kuka] \
        [state_dir:=/tmp/irl_state] [max_demonstrations:=1] \
        [recorder_params:=FILE] [irl_params:=FILE]
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare


def generate_launch_description() -> LaunchDescription:
    """Return the launch description: the arguments, demo_recorder and irl_node."""
    config = PathJoinSubstitution([FindPackageShare('moirl_ros'), 'config'])
    return LaunchDescription([
        DeclareLaunchArgument(
            'robot', default_value='iiwa14',
            description="the recorder's robot when the Scene names none (demo_recorder "
            'robot_name)'),
        DeclareLaunchArgument(
            'task', default_value='kuka',
            description="irl_node's task: the features it learns (kuka, kuka_changed)"),
        DeclareLaunchArgument(
            'state_dir', default_value='',
            description="irl_node's directory for weights and demonstrations ('' keeps "
            'nothing; with one, a restarted irl_node publishes the saved weights at once)'),
        DeclareLaunchArgument(
            'max_demonstrations', default_value='1',
            description='takes the recorder publishes before it stops recording (0: no '
            "limit); 1 as in make demo, so the learner's own motion is not taken as one"),
        DeclareLaunchArgument(
            'recorder_params', default_value=PathJoinSubstitution([config, 'demo_recorder.yaml']),
            description="demo_recorder's params file"),
        DeclareLaunchArgument(
            'irl_params', default_value=PathJoinSubstitution([config, 'irl_node.yaml']),
            description="irl_node's params file"),
        Node(
            package='moirl_ros', executable='demo_recorder', name='demo_recorder',
            output='screen',
            parameters=[LaunchConfiguration('recorder_params'), {
                'mode': 'auto',
                'robot_name': ParameterValue(LaunchConfiguration('robot'), value_type=str),
                'max_demonstrations': LaunchConfiguration('max_demonstrations'),
            }]),
        Node(
            package='moirl_ros', executable='irl_node', name='irl_node', output='screen',
            parameters=[LaunchConfiguration('irl_params'), {
                'task': ParameterValue(LaunchConfiguration('task'), value_type=str),
                'state_dir': ParameterValue(LaunchConfiguration('state_dir'), value_type=str),
            }]),
    ])
