<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ssm_vla_ros</name>
  <version>0.1.0</version>
  <description>The layer below both the robot stack (ssm_vla_policy) and its simulator (piper_sim_bridge): named QoS profiles, the node runtime (typed parameters, diagnostics, a clean exit), ActionChunk conversion both ways, and the Piper driver's joint command encoding that the executor writes and a driver parses.</description>
  <maintainer email="maintainers@ssm-vla.invalid">SSM-VLA maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ssm_vla_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- Installed with pip, pinned in constraints.txt: ssm-vla-models (configs, the interface names, the
       action spaces and the robot description). -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
