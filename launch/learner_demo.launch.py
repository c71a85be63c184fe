"""The learner of the teaching demo: sim_node and the learner mpc_node.

The learner (``learner_mpc``) acts on the weights irl_node publishes on /moirl/weights
(latched: the latest arrive when it starts) and starts its first plan from the latest
demonstration, as in ``make demo``. Start it once the expert of expert_demo.launch.py has
been stopped: the simulation starts again from the scene's start.

    ros2 launch moirl_ros learner_demo.launch.py [scene_file:=FILE] [task:=kuka] \
        [sim_params:=FILE] [mpc_params:=FILE]
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare


def generate_launch_description() -> LaunchDescription:
    """Return the launch description: the arguments, sim_node and learner_mpc."""
    config = PathJoinSubstitution([FindPackageShare('moirl_ros'), 'config'])
    return LaunchDescription([
        DeclareLaunchArgument(
            'scene_file', default_value=PathJoinSubstitution([config, 'kuka.yaml']),
            description="sim_node's scene (goal, boxes, start; the Kuka task by default)"),
        DeclareLaunchArgument(
            'task', default_value='kuka',
            description="the learner's task: the features of its cost (kuka, kuka_changed)"),
        DeclareLaunchArgument(
            'sim_params', default_value=PathJoinSubstitution([config, 'sim_node.yaml']),
            description="sim_node's params file"),
        DeclareLaunchArgument(
            'mpc_params', default_value=PathJoinSubstitution([config, 'mpc_node.yaml']),
            description="mpc_node's params file"),
        Node(
            package='moirl_ros', executable='sim_node', name='sim_node', output='screen',
            parameters=[LaunchConfiguration('sim_params'), {
                'scene_file': ParameterValue(LaunchConfiguration('scene_file'), value_type=str),
            }]),
        Node(
            package='moirl_ros', executable='mpc_node', name='learner_mpc', output='screen',
            parameters=[LaunchConfiguration('mpc_params'), {
                'task': ParameterValue(LaunchConfiguration('task'), value_type=str),
            }]),
    ])
