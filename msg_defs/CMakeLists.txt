cmake_minimum_required(VERSION 3.20)
project(airbrake_msgs)

# Building against the ROS 2 Jazzy wheels from PyPI needs a workaround for their
# exported include directories (cmake/fix_wheel_include_dirs.cmake); on a regular
# ROS 2 installation it changes nothing, so a plain `colcon build` works on both.
include("${CMAKE_CURRENT_LIST_DIR}/cmake/fix_wheel_include_dirs.cmake")

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ValveCommand.msg"
  "msg/ControllerStatus.msg"
  "msg/ValveState.msg"
  "msg/StateEstimate.msg"
  "msg/ReferencePreview.msg"
  "msg/EmergencyStop.msg"
  "msg/ValveOwner.msg"
  "srv/SwitchValveOwner.srv"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)

ament_package()
