"""The teacher of the teaching demo: sim_node and the expert mpc_node.

The expert (``expert_mpc``) plans with the hidden expert weights of ``expert_weights_file``
and ignores /moirl/weights, as in ``make demo``; the recorder of learning.launch.py records
its motion. Stop it (Ctrl-C) once it logs "holding the goal" and demo_recorder "published".

    ros2 launch moirl_ros expert_demo.launch.py \
        expert_weights_file:=runs/latest/expert_weights.yaml \
        [scene_file:=FILE] [task:=kuka] [sim_params:=FILE] [mpc_params:=FILE]
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare


def generate_launch_description() -> LaunchDescription:
    """Return the launch description: the arguments, sim_node and expert_mpc."""
    config = PathJoinSubstitution([FindPackageShare('moirl_ros'), 'config'])
    return LaunchDescription([
        DeclareLaunchArgument(
            'scene_file', default_value=PathJoinSubstitution([config, 'kuka.yaml']),
            description="sim_node's scene (goal, boxes, start; the Kuka task by default)"),
        DeclareLaunchArgument(
            'task', default_value='kuka',
            description="the expert's task: the features of its cost (kuka, kuka_changed)"),
        DeclareLaunchArgument(
            'expert_weights_file', default_value='runs/latest/expert_weights.yaml',
            description="the expert's hidden weights (YAML {feature: weight}; make demo "
            'writes runs/latest/expert_weights.yaml)'),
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
            package='moirl_ros', executable='mpc_node', name='expert_mpc', output='screen',
            parameters=[LaunchConfiguration('mpc_params'), {
                'task': ParameterValue(LaunchConfiguration('task'), value_type=str),
                'weights_file': ParameterValue(LaunchConfiguration('expert_weights_file'),
                                               value_type=str),
                'listen_weights': False,
            }]),
    ])
