"""Command-line tools that drive a ROS graph (not nodes): the launcher of `atomvla run`, `eval ros`,
`record`, `teleop`, `bag play`, the robot preflight, the container health check, a scripted
motion source; cli/ registers them into the `atomvla` command."""
