"""The policy node's logic without ROS: Observation messages to policy frames, and when to replan."""
