"""Start the lcb_ros runtime: sim_bridge_node, policy_node and planner_node, in sim time.

    ros2 launch lcb_ros lcb.launch.py                         # async, the paper's setting
    ros2 launch lcb_ros lcb.launch.py sync:=true              # lockstep + synchronous planner
    ros2 launch lcb_ros lcb.launch.py namespace:=robot1 params_file:=/path/to/my.yaml

Parameters come from config/lcb.yaml (and config/lcb_sync.yaml when sync:=true), then
`params_file` if given. Without ros2 launch (pip installs), `lcb launch` does the same.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

NODES = (("sim_bridge_node", "sim_bridge"), ("policy_node", "policy"), ("planner_node", "planner"))


def _nodes(context):
    config_dir = os.path.join(get_package_share_directory("lcb_ros"), "config")
    params = [os.path.join(config_dir, "lcb.yaml")]
    if LaunchConfiguration("sync").perform(context).lower() in ("1", "true", "yes"):
        params.append(os.path.join(config_dir, "lcb_sync.yaml"))
    extra = LaunchConfiguration("params_file").perform(context)
    if extra:
        params.append(extra)
    namespace = LaunchConfiguration("namespace").perform(context)
    return [
        Node(package="lcb_ros", executable=exe, name=name, namespace=namespace,
             parameters=params, output="screen", emulate_tty=True)
        for exe, name in NODES
    ]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("sync", default_value="false",
                              description="lockstep sim + policy waiting for a fresh latent every k steps"),
        DeclareLaunchArgument("namespace", default_value="", description="namespace for all three nodes"),
        DeclareLaunchArgument("params_file", default_value="", description="extra YAML loaded last"),
        OpaqueFunction(function=_nodes),
    ])
