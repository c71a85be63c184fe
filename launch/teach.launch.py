"""The whole teaching loop with the page in the browser, as ``moirl teach`` starts it.

sim_node, hand_guide, demo_recorder (service mode: the page's Record and Stop), irl_node, the
learner mpc_node (it waits for Execute) and teach_ui; open http://localhost:8080.

    ros2 launch moirl_ros teach.launch.py [scene_file:=FILE] [host:=127.0.0.1] [port:=8080] \
        [state_dir:=/tmp/irl_state]
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare


def generate_launch_description() -> LaunchDescription:
    """Return the launch description: the arguments and the six nodes."""
    config = PathJoinSubstitution([FindPackageShare('moirl_ros'), 'config'])

    def text(name):
        return ParameterValue(LaunchConfiguration(name), value_type=str)
    return LaunchDescription([
        DeclareLaunchArgument(
            'scene_file', default_value=PathJoinSubstitution([config, 'kuka.yaml']),
            description="sim_node's scene"),
        DeclareLaunchArgument(
            'host', default_value='127.0.0.1',
            description="the page's bind address (0.0.0.0 opens it to the network)"),
        DeclareLaunchArgument('port', default_value='8080', description="the page's port"),
        DeclareLaunchArgument(
            'state_dir', default_value='',
            description="irl_node's directory for weights, versions and takes ('' keeps "
            'nothing)'),
        Node(package='moirl_ros', executable='sim_node', name='sim_node', output='screen',
             parameters=[PathJoinSubstitution([config, 'sim_node.yaml']),
                         {'scene_file': text('scene_file')}]),
        Node(package='moirl_ros', executable='hand_guide', name='hand_guide', output='screen',
             parameters=[PathJoinSubstitution([config, 'hand_guide.yaml'])]),
        Node(package='moirl_ros', executable='demo_recorder', name='demo_recorder',
             output='screen',
             parameters=[PathJoinSubstitution([config, 'demo_recorder.yaml']),
                         {'mode': 'service'}]),
        Node(package='moirl_ros', executable='irl_node', name='irl_node', output='screen',
             parameters=[PathJoinSubstitution([config, 'irl_node.yaml']),
                         {'state_dir': text('state_dir')}]),
        Node(package='moirl_ros', executable='mpc_node', name='mpc_node', output='screen',
             parameters=[PathJoinSubstitution([config, 'mpc_node.yaml']), {'enabled': False}]),
        Node(package='moirl_ros', executable='teach_ui', name='teach_ui', output='screen',
             parameters=[PathJoinSubstitution([config, 'teach_ui.yaml']),
                         {'host': text('host'),
                          'port': ParameterValue(LaunchConfiguration('port'), value_type=int)}]),
    ])
