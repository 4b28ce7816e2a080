cmake_minimum_required(VERSION 3.16)
project(hhbus_msgs)

# Interfaces of the hhbus bench graph (see docs/ARCHITECTURE.md).
# Built with rosidl from the ROS 2 Jazzy PyPI wheels; tools/setup.sh sets
# AMENT_PREFIX_PATH / CMAKE_PREFIX_PATH to the virtual environment's prefix.

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/CycleReference.msg"
  "msg/PlantState.msg"
  "msg/DriverCommand.msg"
  "msg/HstCommand.msg"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
