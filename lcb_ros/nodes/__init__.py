"""rclpy shells: each node converts messages (lcb_msgs_py) and schedules calls into a ROS-free core."""
