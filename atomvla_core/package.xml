<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>atomvla_core</name>
  <version>0.1.0</version>
  <description>ROS-free core of the AtomVLA stack: robot spec and kinematics, chunk streaming, policy model, training, data, subtasks, simulation, evaluation.</description>
  <maintainer email="dev@atomvla.org">AtomVLA developers</maintainer>
  <license>Apache-2.0</license>
  <!-- No ROS package: atomvla_core never imports rclpy or messages (tests/unit/test_house_layout.py).
       Python libraries with a rosdep key are named here; the rest (torch, transformers, pin, ruckig,
       mcap, simplejpeg, ...) come from pip: requirements/runtime.txt. -->
  <exec_depend>robot_description</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
