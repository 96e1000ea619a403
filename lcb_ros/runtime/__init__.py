"""Runtime helpers for the ROS 2 side: start nodes as separate processes and stop them together.

Nothing here imports rclpy: supervision must work (and be testable) without a ROS graph.
"""
