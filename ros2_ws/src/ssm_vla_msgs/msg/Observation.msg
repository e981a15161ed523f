# One synchronised observation: everything the policy reads at one control step, and everything a
# bag needs to replay that step.
#
# header.stamp: the reference time the parts were matched against: the camera set's time (the
# midpoint of the camera stamps; their common stamp for synchronised cameras).
# camera_ingest matches the nearest joint state to it (docs/OBSERVATIONS.md).
# header.frame_id: the robot base frame the poses are expressed in ("base_link").

std_msgs/Header header

# The camera set, one entry per configured camera, each carrying its own capture stamp.
CameraFrame[] cameras

# Arm state as the Piper driver reports it: names joint1..joint6 then "gripper".
# position: rad for joint1..joint6, gripper opening in metres (0 = closed) for "gripper".
# velocity: rad/s (may be empty for the gripper). effort: N*m (may be empty).
sensor_msgs/JointState joint_state

# Tool-centre-point pose in header.frame_id, computed by forward kinematics from joint_state.
# Position in metres, orientation as a unit quaternion.
geometry_msgs/PoseStamped ee_pose

# The natural-language instruction in force when the observation was taken (may be empty).
string instruction

# Largest |part stamp - header.stamp| over all cameras and the joint state, in seconds: how
# tightly the parts match.
float64 sync_skew_s
