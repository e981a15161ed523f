cmake_minimum_required(VERSION 3.16)
project(piper_msgs)

# Only the status message of AgileX's piper_msgs (the driver's arm_status), so the stack builds without
# the vendor's workspace. On a robot whose workspace has AgileX's piper_msgs, that one is used instead
# (docs/EXECUTION.md): the definitions are the same.
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/PiperStatusMsg.msg"
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
