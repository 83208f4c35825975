cmake_minimum_required(VERSION 3.8)
project(bci_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/State.msg"
  "msg/Proposal.msg"
  "msg/Action.msg"
  "msg/Query.msg"
  "msg/MotionOnset.msg"
  "msg/Feedback.msg"
  "msg/EegChunk.msg"
  "msg/EegMarker.msg"
  "msg/Weights.msg"
  "msg/Rollout.msg"
  "msg/EpisodeResult.msg"
  "msg/LearnerStats.msg"
  "msg/Phase.msg"
  "msg/Evaluation.msg"
  DEPENDENCIES std_msgs builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
