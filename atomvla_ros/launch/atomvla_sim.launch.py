"""ROS 2 launch file (for ROS installs with `ros2 launch`): the stack against the MuJoCo shim.

    ros2 launch atomvla_ros atomvla_sim.launch.py checkpoint:=/path/to/ckpt [task:=cube_to_bowl]
        [seed:=0] [perturbation:=none] [device:=cpu] [use_sim:=true] [record_dir:=]

With use_sim:=false the shim is not started: run this against the real R1 Lite (vendor drivers
up, see docker/README.md). Parameter defaults come from atomvla_ros/config/<node>.yaml; the
venv CLI `atomvla run sim` starts the same nodes with the same parameters.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    arg = LaunchConfiguration
    args = [
        DeclareLaunchArgument("checkpoint", description="Policy checkpoint directory"),
        DeclareLaunchArgument("task", default_value="cube_to_bowl"),
        DeclareLaunchArgument("seed", default_value="0"),
        DeclareLaunchArgument("perturbation", default_value="none"),
        DeclareLaunchArgument("device", default_value="cpu"),
        DeclareLaunchArgument("image_width", default_value="64"),
        DeclareLaunchArgument("image_height", default_value="64"),
        DeclareLaunchArgument("use_sim", default_value="true"),
        DeclareLaunchArgument("record_dir", default_value="", description="Start recorder_node writing here"),
    ]
    nodes = [
        Node(
            package="atomvla_ros",
            executable="sim_robot_node",
            name="sim_robot_node",
            output="screen",
            condition=IfCondition(arg("use_sim")),
            parameters=[{"task": arg("task"), "seed": arg("seed"), "perturbation": arg("perturbation")}],
        ),
        Node(
            package="atomvla_ros",
            executable="camera_node",
            name="camera_node",
            output="screen",
            parameters=[{"width": arg("image_width"), "height": arg("image_height")}],
        ),
        Node(
            package="atomvla_ros",
            executable="policy_node",
            name="policy_node",
            output="screen",
            parameters=[{"checkpoint": arg("checkpoint"), "device": arg("device")}],
        ),
        Node(package="atomvla_ros", executable="subtask_monitor_node", name="subtask_monitor_node", output="screen"),
        Node(package="atomvla_ros", executable="streamer_node", name="streamer_node", output="screen"),
        Node(
            package="atomvla_ros",
            executable="recorder_node",
            name="recorder_node",
            output="screen",
            condition=IfCondition(PythonExpression(["'", arg("record_dir"), "' != ''"])),
            parameters=[{"out_dir": arg("record_dir")}],
        ),
    ]
    return LaunchDescription(args + nodes)
