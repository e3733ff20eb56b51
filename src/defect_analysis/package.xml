<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>defect_analysis</name>
  <version>0.1.0</version>
  <description>Vibration-defect diagnosis of planed surfaces: Gaussian filter, EMD, PCA, competitive network.</description>
  <maintainer email="planer-dev@example.com">Planer developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>planer_tools</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>planer_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>plant_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-emd-signal-pip</exec_depend>  <!-- PyEMD; no rosdep key -->
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
