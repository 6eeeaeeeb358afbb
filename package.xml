<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dvrk_impedance</name>
  <version>0.1.0</version>
  <description>
    Cartesian impedance control and gravity compensation for the dVRK MTM and a 7-DoF KUKA LBR,
    with a MuJoCo simulator that speaks the dVRK CRTK topics, built from one AMBF (ADF) robot
    description shared with Pinocchio.
  </description>
  <maintainer email="dev@dvrk-impedance.invalid">dvrk_impedance developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- built from interfaces/ of this repository (colcon: add interfaces/ to the base paths) -->
  <exec_depend>crtk_msgs</exec_depend>
  <exec_depend>ambf_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
