# The Piper firmware's status (CAN frame 0x2A1), as AgileX's piper_ctrl_single_node publishes it on arm_status.
# Field for field the definition in AgileX's piper_msgs, so the type hash and the wire format match theirs.
# Codes and what the executor does with them: ssm_vla_policy/execution/firmware_status.py.
uint8 ctrl_mode
uint8 arm_status
uint8 mode_feedback
uint8 teach_status
uint8 motion_status
uint8 trajectory_num
int64 err_code
bool joint_1_angle_limit
bool joint_2_angle_limit
bool joint_3_angle_limit
bool joint_4_angle_limit
bool joint_5_angle_limit
bool joint_6_angle_limit
bool communication_status_joint_1
bool communication_status_joint_2
bool communication_status_joint_3
bool communication_status_joint_4
bool communication_status_joint_5
bool communication_status_joint_6
