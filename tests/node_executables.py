"""The executables the stack installs, as `ros2 run <package> <executable>` names them."""

NODE_EXECUTABLES = [
    ("ssm_vla_policy", "policy_node"),
    ("ssm_vla_policy", "executor"),
    ("ssm_vla_policy", "camera_ingest"),
    ("ssm_vla_policy", "recorder"),
    ("ssm_vla_policy", "robot_state"),
    ("piper_sim_bridge", "sim_bridge"),
]
