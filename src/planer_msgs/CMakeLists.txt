cmake_minimum_required(VERSION 3.16)
project(planer_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/SpindleSample.msg"
  "msg/ActuatorCommand.msg"
  "msg/FeedSample.msg"
  "msg/RunoutReference.msg"
  "msg/ControllerStatus.msg"
  "msg/MachiningParameters.msg"
  "msg/PhotometricFrame.msg"
  "msg/SurfaceProfile.msg"
  "msg/SurfaceQuality.msg"
  "msg/DefectDiagnosis.msg"
  "action/Identify.action"
  DEPENDENCIES builtin_interfaces std_msgs sensor_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
