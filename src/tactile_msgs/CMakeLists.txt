cmake_minimum_required(VERSION 3.8)
project(tactile_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TapEvent.msg"
  "msg/MarkerFrame.msg"
  "msg/TapObservation.msg"
  "msg/GaussianMixture.msg"
  "msg/QuantityEstimate.msg"
  "msg/TactilePrediction.msg"
  "msg/Decision.msg"
  "srv/MoveTo.srv"
  "srv/StartEpisodes.srv"
  "action/Tap.action"
  DEPENDENCIES std_msgs geometry_msgs builtin_interfaces action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
