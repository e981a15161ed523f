"""What the robot stack (ssm_vla_policy) and the simulator (piper_sim_bridge) share, below both: QoS profiles, the
node runtime, ActionChunk messages both ways, and the Piper driver's joint command encoding."""
