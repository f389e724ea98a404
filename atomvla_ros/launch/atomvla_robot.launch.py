"""ROS 2 launch file (for ROS installs with `ros2 launch`): the stack on the real R1 Lite, no shim.

    ros2 run atomvla_ros preflight --cameras head        # first: exit code 0 only if the robot is ready
    ros2 launch atomvla_ros atomvla_robot.launch.py checkpoint:=/path/to/ckpt [shadow:=true]
        [device:=cpu] [image_width:=160] [image_height:=96] [record_dir:=]

shadow:=true (the default) publishes the streamer's commands under /atomvla/shadow/... and
nothing on the vendor command topics: watch what the policy would do, then relaunch with
shadow:=false to move the robot. Publish the task on /atomvla/instruction (std_msgs/String,
transient local). The venv CLI `atomvla run robot` runs the preflight and the same nodes in one
command. image_width/height must match the checkpoint's (its config.json, backbone.image_size).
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
        DeclareLaunchArgument("shadow", default_value="true", description="true: commands to /atomvla/shadow/..."),
        DeclareLaunchArgument("device", default_value="cpu"),
        DeclareLaunchArgument("image_width", default_value="160"),
        DeclareLaunchArgument("image_height", default_value="96"),
        DeclareLaunchArgument("record_dir", default_value="", description="Start recorder_node writing here"),
    ]
    nodes = [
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
        Node(
            package="atomvla_ros",
            executable="streamer_node",
            name="streamer_node",
            output="screen",
            parameters=[{"shadow": PythonExpression(["'", arg("shadow"), "'.lower() == 'true'"])}],
        ),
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
