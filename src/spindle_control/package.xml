<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>spindle_control</name>
  <version>0.1.0</version>
  <description>Encoder-synchronised LQG run-out compensation and vibration cancellation controller.</description>
  <maintainer email="planer-dev@example.com">Planer developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>planer_tools</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>planer_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-control-pip</exec_depend>  <!-- no rosdep key for python-control on Python 3 -->
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
