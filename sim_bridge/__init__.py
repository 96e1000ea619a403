"""sim_bridge: ROS-free pybullet stand-ins for the robot (Language-Table pushing; CALVIN-style Panda)."""
