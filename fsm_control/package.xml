<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fsm_control</name>
  <version>0.1.0</version>
  <description>Control laws (PID, PID+DOB, PID+ARC) for fast steering mirrors and the switchable controller node.</description>
  <maintainer email="fsm-suite@example.com">FSM suite maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>fsm_msgs_py</exec_depend>
  <exec_depend>fsm_runtime</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
