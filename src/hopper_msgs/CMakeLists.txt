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
  "msg/AppliedTorque.msg"
  DEPENDENCIES std_msgs
)

# ROS 2 from PyPI wheels: the wheels' prefix (the interpreter's, a venv) holds std_msgs & co. and
# their ament index. An environment hook puts it on AMENT_PREFIX_PATH, so that a sourced
# install/setup.bash is all that `ros2 interface`, `ros2 pkg` and `ros2 launch` need. On a
# regular ROS 2 install that prefix has no ament index and no hook is installed.
execute_process(COMMAND "${Python3_EXECUTABLE}" -c "import sys; print(sys.prefix)"
  OUTPUT_VARIABLE HOPPER_WHEEL_PREFIX OUTPUT_STRIP_TRAILING_WHITESPACE)
if(EXISTS "${HOPPER_WHEEL_PREFIX}/share/ament_index/resource_index/packages/rclpy")
  message(STATUS "hopper_msgs: ROS 2 wheels in ${HOPPER_WHEEL_PREFIX}: environment hook")
  ament_environment_hooks(
    "${CMAKE_CURRENT_SOURCE_DIR}/env-hooks/wheel_prefix.dsv.in"
    "${CMAKE_CURRENT_SOURCE_DIR}/env-hooks/wheel_prefix.sh.in")
endif()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
