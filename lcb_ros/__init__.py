"""lcb_ros: Latent Codes as Bridges on ROS 2. ROS-free cores here; rclpy shells in lcb_ros.nodes."""
__version__ = "0.1.0"
