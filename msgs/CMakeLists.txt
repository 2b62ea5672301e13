cmake_minimum_required(VERSION 3.8)
project(furuta_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/QubeState.msg"
  "msg/QubeCommand.msg"
  "msg/EpisodeRequest.msg"
  "msg/EpisodeResult.msg"
  "msg/Candidate.msg"
  "msg/Evaluation.msg"
  "msg/ParetoPoint.msg"
  "msg/ParetoFront.msg"
  DEPENDENCIES builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
