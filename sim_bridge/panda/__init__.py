"""The 7-DoF Franka Panda tabletop in the CALVIN convention (ROS-free; see docs/panda.md)."""
