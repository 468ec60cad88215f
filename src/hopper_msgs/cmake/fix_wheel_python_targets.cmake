# The ROS 2 Jazzy wheels on PyPI export CMake targets `<pkg>::<pkg>__rosidl_generator_py` whose
# INTERFACE_INCLUDE_DIRECTORIES name the Python and NumPy headers of the machine that built the
# wheels (/opt/python/cp311-cp311/...). CMake refuses to generate with a non-existent include
# directory, so every message package that depends on std_msgs & co. fails to configure.
# This replaces those paths by the local interpreter's, for the targets that carry a path that
# does not exist here. On a regular ROS install every path exists and nothing is changed.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)

function(hopper_fix_wheel_python_targets)
  foreach(pkg IN LISTS ARGN)
    find_package(${pkg} QUIET)
    set(target "${pkg}::${pkg}__rosidl_generator_py")
    if(NOT TARGET ${target})
      continue()
    endif()
    get_target_property(dirs ${target} INTERFACE_INCLUDE_DIRECTORIES)
    set(broken FALSE)
    foreach(dir IN LISTS dirs)
      if(NOT dir MATCHES "^\\$<" AND NOT EXISTS "${dir}")
        set(broken TRUE)
      endif()
    endforeach()
    if(broken)
      message(STATUS "hopper_msgs: repairing include paths of ${target}")
      set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES
        "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
    endif()
  endforeach()
endfunction()
