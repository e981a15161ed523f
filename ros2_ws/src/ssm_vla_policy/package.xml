<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ssm_vla_policy</name>
  <version>0.1.0</version>
  <description>SSM-VLA on an AgileX Piper: camera ingestion, the policy node, the trajectory executor, the episode recorder, the node-graph description with its launch file, and the ssm-vla command-line tool.</description>
  <maintainer email="maintainers@ssm-vla.invalid">SSM-VLA maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>ssm_vla_msgs</exec_depend>
  <exec_depend>ssm_vla_ros</exec_depend>
  <exec_depend>piper_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- Python packages from PyPI (pinned in the repository's constraints.txt); rosdep keys where they exist. -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- Installed with pip, pinned in constraints.txt (no rosdep key, or rosdep's would duplicate the
       pip build): ssm-vla-models (../../../models), torch, pin, ruckig, rosbags, mcap, pybullet,
       opencv-python-headless, safetensors, tqdm. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
