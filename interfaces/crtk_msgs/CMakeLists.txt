cmake_minimum_required(VERSION 3.8)
project(crtk_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/CartesianImpedance.msg"
  "msg/CartesianImpedanceHalfPlaneGains.msg"
  "msg/OperatingState.msg"
  "msg/StringStamped.msg"
  "srv/QueryForwardKinematics.srv"
  "srv/QueryInverseKinematics.srv"
  "srv/TriggerOperatingState.srv"
  DEPENDENCIES std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
