<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hopper_bringup</name>
  <version>0.1.0</version>
  <description>Launcher, configuration and command-line tools of the hopper.</description>
  <maintainer email="hopper-dev@example.org">hopper developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>hopper_sim</exec_depend>
  <exec_depend>hopper_control</exec_depend>
  <exec_depend>hopper_msgs</exec_depend>
  <exec_depend>hopper_runtime</exec_depend>
  <exec_depend>hopper_ident</exec_depend>
  <exec_depend>hopper_design</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>hopper_bag</exec_depend>
  <exec_depend>hopper_hw</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
