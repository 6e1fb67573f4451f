"""MCAP writing and reading (ROS 2 profile)."""
