cmake_minimum_required(VERSION 3.20)
project(airbrake_msgs)

# Building against the ROS 2 Jazzy wheels from PyPI needs a workaround for their
# exported include directories: pass
#   -DCMAKE_PROJECT_INCLUDE=<this dir>/cmake/fix_wheel_include_dirs.cmake
# (tools/setup_env.sh and test/test_packaging.py do). On a regular ROS 2
# installation nothing extra is needed.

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
