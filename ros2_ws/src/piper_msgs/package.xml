<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>piper_msgs</name>
  <version>0.1.0</version>
  <description>The AgileX Piper driver's firmware status message (PiperStatusMsg on arm_status), defined exactly as in AgileX's piper_msgs so the SSM-VLA executor and the sim bridge speak it without the vendor's workspace.</description>
  <maintainer email="maintainers@ssm-vla.invalid">SSM-VLA maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
