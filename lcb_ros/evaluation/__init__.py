"""In-process evaluation: the same cores the ROS nodes run, in one deterministic loop (no ROS)."""
