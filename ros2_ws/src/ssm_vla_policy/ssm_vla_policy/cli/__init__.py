"""The `ssm-vla` commands that need the robot stack's ROS graph (doctor, graph, launch, demo, bench, collect, eval,
faults). The host and the ROS-free commands are in `ssm_vla.cli`; these join it through the `ssm_vla.cli`
entry-point group (setup.py)."""
