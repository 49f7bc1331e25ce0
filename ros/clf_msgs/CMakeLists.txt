cmake_minimum_required(VERSION 3.8)
project(clf_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)

# Keep this list in step with crates/recording/src/msg.rs (the Rust side embeds the same files).
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ActuatorCommand.msg"
  "msg/ActuatorState.msg"
  "msg/ContactEstimate.msg"
  "msg/ContactTruth.msg"
  "msg/Force.msg"
  "msg/Marker.msg"
  "msg/Markers.msg"
  "msg/ProtocolEvent.msg"
  "msg/Shape.msg"
  "msg/StrainFrame.msg"
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
