cmake_minimum_required(VERSION 3.16)
project(formclosure_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(shape_msgs REQUIRED)
find_package(action_msgs REQUIRED)
find_package(rcl_interfaces REQUIRED)
find_package(trajectory_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Grasp.msg"
  "msg/CollisionObject.msg"
  "msg/GripperTranslation.msg"
  "srv/PlanGrasp.srv"
  "srv/ListFaces.srv"
  "action/ComputeGrasp.action"
  DEPENDENCIES geometry_msgs shape_msgs action_msgs rcl_interfaces trajectory_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
