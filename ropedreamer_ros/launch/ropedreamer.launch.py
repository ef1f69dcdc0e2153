"""Start sim, predictor and recorder (and the planner with planner:=true) with config/ropedreamer.yaml.

ros2 launch ropedreamer_ros ropedreamer.launch.py                      # the shipped checkpoint
ros2 launch ropedreamer_ros ropedreamer.launch.py checkpoint:=/path/to/best.pt rviz:=true
ros2 launch ropedreamer_ros ropedreamer.launch.py planner:=true        # then publish a goal on /rope/goal
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    share = Path(get_package_share_directory("ropedreamer_ros"))
    params = str(share / "config" / "ropedreamer.yaml")
    checkpoint = LaunchConfiguration("checkpoint")
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "checkpoint", default_value="", description="RopeDreamer checkpoint (.pt); empty: the shipped one"
            ),
            DeclareLaunchArgument(
                "bag", default_value="", description="bag directory for the recorder (default rope_<date>_<time>)"
            ),
            DeclareLaunchArgument("rviz", default_value="false", description="also start RViz with the rope view"),
            DeclareLaunchArgument(
                "planner", default_value="false", description="also start the MPC planner (goals on /rope/goal)"
            ),
            Node(package="ropedreamer_ros", executable="sim", name="rope_sim", parameters=[params], output="screen"),
            Node(
                package="ropedreamer_ros",
                executable="predictor",
                name="rope_predictor",
                parameters=[params, {"checkpoint": checkpoint}],
                output="screen",
            ),
            Node(
                package="ropedreamer_ros",
                executable="recorder",
                name="rope_recorder",
                parameters=[params, {"output_dir": LaunchConfiguration("bag")}],
                output="screen",
            ),
            Node(
                package="ropedreamer_ros",
                executable="planner",
                name="rope_planner",
                parameters=[params, {"checkpoint": checkpoint}],
                condition=IfCondition(LaunchConfiguration("planner")),
                output="screen",
            ),
            Node(
                package="rviz2",
                executable="rviz2",
                arguments=["-d", str(share / "config" / "ropedreamer.rviz")],
                condition=IfCondition(LaunchConfiguration("rviz")),
            ),
        ]
    )
