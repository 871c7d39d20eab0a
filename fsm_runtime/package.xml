<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fsm_runtime</name>
  <version>0.1.0</version>
  <description>What every node of the FSM suite shares: start-up shim, parameter declaration, diagnostics, spin loop and the lossless start-up and stop protocol.</description>
  <maintainer email="fsm-suite@example.com">FSM suite maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>fsm_msgs_py</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
