"""ROS 2 launch file for the sff_twin digital twin.

    ros2 launch launch/sff_twin.launch.py
    ros2 launch launch/sff_twin.launch.py namespace:=/arm1 params_file:=config/presets/paper_section4.yaml
    ros2 launch launch/sff_twin.launch.py record:=run.mcap binary:=target/release/sff_twin

Arguments:
    binary       the sff_twin executable (default: sff_twin on PATH)
    namespace    the node's namespace (default /)
    node_name    the node's name (default sff_twin)
    params_file  a ROS 2 parameter file (`sff_twin: ros__parameters: ...`), optional
    record       record every published topic into this MCAP file, optional
    params       extra `name:=value` overrides, space-separated, optional

The node reads ROS_DOMAIN_ID from the environment like any ROS 2 node. `twin_command` builds
the command line from plain strings, so it can be checked without a ROS installation.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch.substitutions import LaunchConfiguration

ARGUMENTS = {
    "binary": ("sff_twin", "the sff_twin executable"),
    "namespace": ("/", "the node's namespace"),
    "node_name": ("sff_twin", "the node's name"),
    "params_file": ("", "a ROS 2 parameter file (optional)"),
    "record": ("", "record every published topic into this MCAP file (optional)"),
    "params": ("", "extra name:=value overrides, space-separated (optional)"),
}


def twin_command(binary, namespace, node_name, params_file="", record="", params=""):
    """The node's command line: `run`, the recording, and a standard --ros-args block."""
    cmd = [binary, "run"]
    if record:
        cmd += ["--record", record]
    cmd += ["--ros-args", "-r", f"__ns:={namespace}", "-r", f"__node:={node_name}"]
    if params_file:
        cmd += ["--params-file", params_file]
    for p in params.split():
        cmd += ["-p", p]
    return cmd


def _launch_setup(context):
    values = {k: LaunchConfiguration(k).perform(context) for k in ARGUMENTS}
    return [ExecuteProcess(cmd=twin_command(**values), output="screen", name="sff_twin",
                           sigterm_timeout="5")]


def generate_launch_description():
    return LaunchDescription(
        [DeclareLaunchArgument(k, default_value=d, description=text)
         for k, (d, text) in ARGUMENTS.items()]
        + [OpaqueFunction(function=_launch_setup)])
