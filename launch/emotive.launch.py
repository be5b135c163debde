"""Launch emotive_node in a camera's namespace (real ROS 2 installs; `launch` is not on PyPI).

    ros2 launch emotive_ros emotive.launch.py namespace:=/cam1 checkpoint:=/path/model.pt
    ros2 launch emotive_ros emotive.launch.py --show-args      # every argument

One launch argument per node parameter (`emotive_stream.settings.for_front_end("node")`); an argument left
at its default `(params file)` keeps the value of `params_file`. `namespace` is the camera's:
the node reads `<namespace>/events` and `<namespace>/camera_info`. `discovery_range` sets
ROS_AUTOMATIC_DISCOVERY_RANGE for this node only (not for the launch that includes this one).
"""

from __future__ import annotations

import os

import yaml
from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from emotive_stream.settings import for_front_end
from launch import LaunchContext, LaunchDescription

#: The node's parameters (the settings schema's node front end).
PARAMETERS = for_front_end("node")
#: Default of every parameter argument: "keep the params file's value".
FROM_FILE = "(params file)"


def _overrides(context: LaunchContext) -> dict[str, object]:
    """The parameter arguments given on the command line, typed like their table entries."""
    out: dict[str, object] = {}
    for p in PARAMETERS:
        text = context.launch_configurations.get(p.name, FROM_FILE)
        if text == FROM_FILE:
            continue
        out[p.name] = text if p.kind == "str" else yaml.safe_load(text)
    return out


def _node(context: LaunchContext) -> list[Node]:
    return [
        Node(
            package="emotive_ros",
            executable="emotive_node",
            name="emotive_node",
            namespace=LaunchConfiguration("namespace"),
            output="screen",
            emulate_tty=True,
            parameters=[LaunchConfiguration("params_file"), _overrides(context)],
            additional_env={"ROS_AUTOMATIC_DISCOVERY_RANGE": LaunchConfiguration("discovery_range")},
        )
    ]


def generate_launch_description() -> LaunchDescription:
    params = os.path.join(get_package_share_directory("emotive_ros"), "config", "emotive_node.yaml")
    declared = [
        DeclareLaunchArgument(
            "namespace", default_value="event_camera", description="the camera's namespace"
        ),
        DeclareLaunchArgument(
            "params_file", default_value=params, description="YAML parameters file (/**: key)"
        ),
        DeclareLaunchArgument(
            "discovery_range",
            default_value="LOCALHOST",
            description="ROS_AUTOMATIC_DISCOVERY_RANGE of this node only (LOCALHOST, SUBNET, OFF)",
        ),
    ]
    declared += [
        DeclareLaunchArgument(
            p.name, default_value=FROM_FILE, description=f"{p.description} (default {p.default!r})"
        )
        for p in PARAMETERS
    ]
    return LaunchDescription([*declared, OpaqueFunction(function=_node)])
