"""ros2 launch dmpc_pitch loop.launch.py controller:=dmpc|compensator sim_time:=true|false
sim_process:=false|true ...

The same graph as ``dmpc-pitch run`` (dmpc_pitch/launcher.py), for a ROS 2 installation with
``launch_ros``: one process per node, the nominal params file of the chosen controller (plus
``extra_config``, e.g. a robustness corner), ``use_sim_time``, the plant's ``duration_s``.
When the plant ends the run (``duration_s`` > 0) the whole launch shuts down.

Every Node is given ``namespace="/"``: launch_ros writes a Node's dict parameters under
the node's full name only when name and namespace are both given, and under ``/**``
otherwise, and a ``/**`` value loses to the params file's own ``plant:`` section whatever
the order (docs/parameters.md, "Precedence"): ``duration:=10.0`` would not reach the plant.
With ``sim_process:=true`` the actuator, sensor and plant nodes run in one process, the
``simulator`` executable (as ``dmpc-pitch run --sim-process``; each stays its own node). That
Node is given no name (a name would rename all three nodes of the process), so its dicts go
under ``/**``; the plant's ``duration_s`` goes in a params file of its own, keyed by the
plant's name, after the others.
The launch packages are not on PyPI; test_launch_file.py emulates how launch_ros builds
each node's command line and resolves it as rcl does.
"""

import os
import tempfile

import yaml
from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from dmpc_pitch.config.kinds import COMPOSED, CONTROLLER_NODE, DEFAULT_CONFIG, loop_nodes
from launch import LaunchDescription


def _nodes(context):
    controller = LaunchConfiguration("controller").perform(context)
    if controller not in CONTROLLER_NODE:
        raise RuntimeError(f"controller:={controller}: expected one of {', '.join(CONTROLLER_NODE)}")
    sim = LaunchConfiguration("sim_time").perform(context).lower() in ("true", "1", "yes")
    share = get_package_share_directory("dmpc_pitch")
    files = [os.path.join(share, "config", DEFAULT_CONFIG[controller])]
    extra = LaunchConfiguration("extra_config").perform(context)
    if extra:
        files.append(extra if os.path.isabs(extra) else os.path.join(share, "config", extra))
    common = [*files, {"use_sim_time": sim}]
    duration = float(LaunchConfiguration("duration").perform(context))
    composed = ()
    if LaunchConfiguration("sim_process").perform(context).lower() in ("true", "1", "yes"):
        composed = COMPOSED["simulator"].nodes
        folder = tempfile.mkdtemp(prefix="dmpc_pitch_launch_")
        own = os.path.join(folder, "plant_duration.yaml")
        with open(own, "w", encoding="utf-8") as f:
            yaml.safe_dump({"/plant": {"ros__parameters": {"duration_s": duration}}}, f)
        # no name: one process, three nodes (module doc)
        plant = Node(package="dmpc_pitch", executable="simulator", namespace="/", output="screen",
                     parameters=[*common, own])
    else:
        # namespace "/": the dicts go under "/plant" etc., not "/**" (module doc)
        plant = Node(package="dmpc_pitch", executable="plant", name="plant", namespace="/", output="screen",
                     parameters=[*common, {"duration_s": duration}])
    nodes = [Node(package="dmpc_pitch", executable=exe, name=exe, namespace="/", output="screen",
                  parameters=common)
             for exe in loop_nodes(controller) if exe != "plant" and exe not in composed]
    end = RegisterEventHandler(OnProcessExit(target_action=plant,
                                             on_exit=[EmitEvent(event=Shutdown(reason="end of run"))]))
    return [*nodes, plant, end]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("controller", default_value="dmpc", description="dmpc or compensator"),
        DeclareLaunchArgument("sim_time", default_value="true",
                              description="true: the plant drives /clock (lockstep); false: wall clock"),
        DeclareLaunchArgument("duration", default_value="50.0",
                              description="seconds of (simulated) time, 0: until stopped"),
        DeclareLaunchArgument("extra_config", default_value="",
                              description="a second params file, e.g. corner_a0.6_d1.4.yaml"),
        DeclareLaunchArgument("sim_process", default_value="false",
                              description="true: actuator, sensor and plant nodes in one process "
                                          "(the simulator executable)"),
        OpaqueFunction(function=_nodes),
    ])
