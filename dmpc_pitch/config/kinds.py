"""The one table of node kinds: name (= executable), module, what it does.

Imports nothing but the standard library, so that ``setup.py`` (entry points) and the
launch file can read it without the package's dependencies.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class NodeKind:
    """One executable of the package (``ros2 run dmpc_pitch <name>``)."""

    name: str            # node name and executable name
    module: str          # module with ``main()``
    doc: str             # what it does, one line (docs, --help)
    law: str = ""        # controller nodes: the control law it runs ('dmpc', 'compensator')
    loop: bool = True    # one of the closed loop's nodes (the launcher starts them)


NODE_KINDS: dict[str, NodeKind] = {k.name: k for k in (
    NodeKind("plant", "dmpc_pitch.nodes.plant_node",
             "body eq. (1)-(10); publishes /clock (sim-time), /pitch/true, /pitch_rate/true"),
    NodeKind("actuator", "dmpc_pitch.nodes.actuator_node",
             "delay Td, fin limit, Ga eq. (11); /fin/command -> /fin/deflection"),
    NodeKind("sensor", "dmpc_pitch.nodes.sensor_node",
             "Gs eq. (11) and the integrated pitch; /pitch_rate/true -> /imu"),
    NodeKind("controller", "dmpc_pitch.nodes.dmpc_node",
             "DMPC eq. (13)-(22); /imu + /pitch/reference -> /fin/command", law="dmpc"),
    NodeKind("compensator", "dmpc_pitch.nodes.compensator_node",
             "compensator eq. (23)-(24); /imu + /pitch/reference -> /fin/command", law="compensator"),
    NodeKind("reference", "dmpc_pitch.nodes.reference_node", "setpoint profile; /pitch/reference"),
    NodeKind("recorder", "dmpc_pitch.bag.recorder_node",
             "records the loop's topics to one MCAP file", loop=False),
    NodeKind("replay", "dmpc_pitch.bag.replay_node",
             "publishes a recording's messages with their timing and QoS", loop=False),
    NodeKind("live", "dmpc_pitch.nodes.live_node",
             "serves the loop's topics to Foxglove (WebSocket, ros2msg + CDR) and the controllers' "
             "run-time parameters", loop=False),
)}

@dataclass(frozen=True)
class Composition:
    """An executable that runs several of the nodes above in one process, on one executor
    (as in ROS 2 composition: each keeps its own name, parameters and topics)."""

    name: str            # executable name
    module: str          # module with ``main()``
    nodes: tuple         # the node kinds it runs, in creation order
    doc: str


COMPOSED: dict[str, Composition] = {c.name: c for c in (
    Composition("simulator", "dmpc_pitch.nodes.simulator_node", ("actuator", "sensor", "plant"),
                "the simulator side of the loop (actuator, sensor, plant nodes) in one process "
                "on one executor (dmpc-pitch run --sim-process)"),
)}


def module_of(name: str) -> str:
    """The module whose ``main()`` an executable of the package runs (a node or a composition)."""
    if name in NODE_KINDS:
        return NODE_KINDS[name].module
    return COMPOSED[name].module


#: control law -> the controller node that runs it
CONTROLLER_NODE: dict[str, str] = {k.law: k.name for k in NODE_KINDS.values() if k.law}
#: the nominal params file of each law (in config/)
DEFAULT_CONFIG: dict[str, str] = {"dmpc": "dmpc_nominal.yaml", "compensator": "compensator_nominal.yaml"}
#: start order of the loop (the plant, the clock source, last)
LOOP_ORDER = ("actuator", "sensor", "<controller>", "reference", "plant")


def loop_nodes(law: str) -> list[str]:
    """The loop's nodes in start order for the control law ``law``."""
    if law not in CONTROLLER_NODE:
        raise ValueError(f"controller = {law!r}: expected one of {', '.join(CONTROLLER_NODE)}")
    return [CONTROLLER_NODE[law] if n == "<controller>" else n for n in LOOP_ORDER]


def entry_points() -> dict[str, str]:
    """console_scripts of every node: name -> 'dmpc_pitch.nodes.entry:main' (which knows the
    kind from the executable's name, installs the stop handling, then imports ``module``
    and runs its ``main``)."""
    return dict.fromkeys([*NODE_KINDS, *COMPOSED], "dmpc_pitch.nodes.entry:main")
