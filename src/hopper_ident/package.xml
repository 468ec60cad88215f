<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hopper_ident</name>
  <version>0.1.0</version>
  <description>Replay of recorded hopping runs through the model (compare) and identification of
    its friction and damping terms from them (identify). Pure Python, no ROS graph.</description>
  <maintainer email="hopper-dev@example.org">hopper developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>hopper_sim</exec_depend>
  <exec_depend>hopper_control</exec_depend>
  <exec_depend>hopper_bag</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-threadpoolctl</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-mcap</exec_depend>
  <exec_depend>python3-mcap-ros2</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
