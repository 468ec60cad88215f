<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hopper_hw</name>
  <version>0.1.0</version>
  <description>Hardware driver of the hopper's leg (ODrive 0.5.x ASCII protocol over a serial port) and an emulator of that hardware on a pseudo-terminal.</description>
  <maintainer email="hopper-dev@example.org">hopper developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>hopper_msgs</exec_depend>
  <exec_depend>hopper_runtime</exec_depend>
  <exec_depend>hopper_sim</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
