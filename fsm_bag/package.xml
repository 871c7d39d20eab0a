<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fsm_bag</name>
  <version>0.1.0</version>
  <description>rosbag2 MCAP bags without a ROS node: writer, readers, recovery of cut-off files, metadata, bag info and typed series of the contract types.</description>
  <maintainer email="fsm-suite@example.com">FSM suite maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>fsm_msgs_py</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-lz4</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
