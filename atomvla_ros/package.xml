<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>atomvla_ros</name>
  <version>0.1.0</version>
  <description>Thin rclpy nodes around atomvla_core: sim robot shim, cameras, policy, streamer, subtask monitor, recorder.</description>
  <maintainer email="dev@atomvla.org">AtomVLA developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>atomvla_core</exec_depend>
  <exec_depend>robot_description</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
