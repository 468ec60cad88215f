cmake_minimum_required(VERSION 3.16)
project(hopper_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

# ROS 2 from PyPI wheels: repair the include paths baked into the wheels' exported targets.
# No-op on a regular ROS 2 install (see the module for the why).
include(cmake/fix_wheel_python_targets.cmake)
hopper_fix_wheel_python_targets(std_msgs builtin_interfaces service_msgs
  type_description_interfaces rosidl_runtime_py)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/LegSensors.msg"
  "msg/TorqueCommand.msg"
  "msg/HopperState.msg"
  "msg/PhaseEvent.msg"
  "msg/HopSummary.msg"
  "msg/PlantInfo.msg"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
