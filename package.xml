<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lcb_ros</name>
  <version>0.1.0</version>
  <description>Latent Codes as Bridges on ROS 2: a slow multimodal LLM planner publishes an ACT latent, a fast
    language-conditioned policy acts on it, a pybullet bridge stands in for the robot.</description>
  <maintainer email="maintainers@lcb-ros.invalid">lcb_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- torch, transformers, peft, pybullet, rosbags, safetensors come from pip (no rosdep keys for
       the versions needed); see README "Installing on a full ROS 2 Jazzy". -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
