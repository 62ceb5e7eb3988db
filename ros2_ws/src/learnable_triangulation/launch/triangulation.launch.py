"""Start triangulation_node with a parameter file, and optionally RViz2 showing its output.

    ros2 launch learnable_triangulation triangulation.launch.py \
        params_file:=/path/to/my_rig.yaml rviz:=true

Arguments:
    params_file  ROS parameter file for the node (default: the package's
                 config/triangulation_node.yaml; copy it and set cameras and rig_file).
    namespace    namespace of the node (its outputs are <namespace>/triangulation_node/...).
    use_sim_time true when replaying a bag with a /clock.
    rviz         true: also start rviz2 with rviz/triangulation.rviz (fixed frame "world").
    log_level    the node's log level (debug, info, warn, error).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description() -> LaunchDescription:
    share = FindPackageShare("learnable_triangulation")
    params_file = LaunchConfiguration("params_file")
    namespace = LaunchConfiguration("namespace")
    use_sim_time = LaunchConfiguration("use_sim_time")
    rviz = LaunchConfiguration("rviz")
    log_level = LaunchConfiguration("log_level")

    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "params_file",
                default_value=PathJoinSubstitution([share, "config", "triangulation_node.yaml"]),
                description="Parameter file of triangulation_node",
            ),
            DeclareLaunchArgument("namespace", default_value="", description="Namespace of the node"),
            DeclareLaunchArgument(
                "use_sim_time", default_value="false", description="Use /clock (bag replay)"
            ),
            DeclareLaunchArgument(
                "rviz", default_value="false", description="Start RViz2 with the package's config"
            ),
            DeclareLaunchArgument("log_level", default_value="info", description="Log level of the node"),
            Node(
                package="learnable_triangulation",
                executable="triangulation_node",
                name="triangulation_node",
                namespace=namespace,
                parameters=[params_file, {"use_sim_time": use_sim_time}],
                arguments=["--ros-args", "--log-level", log_level],
                output="screen",
                emulate_tty=True,
            ),
            Node(
                package="rviz2",
                executable="rviz2",
                name="rviz2",
                arguments=["-d", PathJoinSubstitution([share, "rviz", "triangulation.rviz"])],
                parameters=[{"use_sim_time": use_sim_time}],
                condition=IfCondition(rviz),
                output="screen",
            ),
        ]
    )
