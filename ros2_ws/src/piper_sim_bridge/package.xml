<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>piper_sim_bridge</name>
  <version>0.1.0</version>
  <description>PyBullet stand-in for the AgileX Piper and its ROS 2 driver: the same topics (joint_states_single, joint_ctrl_single, end_pose, enable_flag), plus simulated RGB-D cameras and a language-conditioned task suite.</description>
  <maintainer email="maintainers@ssm-vla.invalid">SSM-VLA maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>ssm_vla_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>piper_msgs</exec_depend>
  <!-- The node runtime, QoS profiles, chunk messages and the driver's command encoding it shares with the
       robot stack; never the robot stack itself, which must install and run without the simulator. -->
  <exec_depend>ssm_vla_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- Installed with pip, pinned in constraints.txt (no rosdep key, or rosdep's would duplicate the
       pip build): pybullet, pin (Pinocchio), opencv-python-headless, ssm-vla-models (the robot
       description and kinematics). -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
