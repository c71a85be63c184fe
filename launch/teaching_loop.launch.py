"""The teaching loop in one launch: sim_node, demo_recorder, irl_node and the expert mpc_node.

learning.launch.py (demo_recorder, irl_node) with expert_demo.launch.py (sim_node, the expert
``expert_mpc``), so the nodes of ``make demo``'s teaching half start side by side with its
parameters: the expert demonstrates, the recorder records one take, irl_node learns from it.
Then, as ``make demo`` does, stop this launch and run learning.launch.py and
learner_demo.launch.py for the learner (or launch the two halves apart from the start).

    ros2 launch moirl_ros teaching_loop.launch.py \
        expert_weights_file:=runs/latest/expert_weights.yaml [scene_file:=FILE] \
        [robot:=iiwa14] [task:=kuka] [state_dir:=DIR] [max_demonstrations:=1] \
        [sim_params:=FILE] [recorder_params:=FILE] [irl_params:=FILE] [mpc_params:=FILE]
"""

from launch import LaunchDescription
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import PathJoinSubstitution
from launch_ros.substitutions import FindPackageShare


def generate_launch_description() -> LaunchDescription:
    """Return the launch description: learning.launch.py and expert_demo.launch.py."""
    here = PathJoinSubstitution([FindPackageShare('moirl_ros'), 'launch'])
    return LaunchDescription([
        IncludeLaunchDescription(PythonLaunchDescriptionSource(
            PathJoinSubstitution([here, name]))) for name in ('learning.launch.py',
                                                              'expert_demo.launch.py')
    ])
