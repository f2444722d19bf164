cmake_minimum_required(VERSION 3.10)
project(tlroa_msgs)

find_package(ament_cmake REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(rosidl_default_generators REQUIRED)

# Keep this list and src/wire.rs in step: tests/wire.rs parses msg/*.msg and
# fails when the Rust types drift.
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ConverterMeasurement.msg"
  "msg/RampMargin.msg"
  "msg/StabilityMargin.msg"
  "msg/ClearingWindows.msg"
  "msg/TlroaBoundary.msg"
  "msg/ConverterSummary.msg"
  "msg/FarmSummary.msg"
  DEPENDENCIES builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
