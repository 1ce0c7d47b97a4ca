"""launch/loop.launch.py as launch_ros runs it, emulated (the launch packages are not on PyPI).

The emulation follows launch_ros (jazzy) ``actions/node.py``: a Node's command line is
``<exe> --ros-args -r __node:=<name> [-r __ns:=<ns>] --params-file ...`` with one
``--params-file`` per parameters entry, in order; a dict entry becomes a temporary YAML
file keyed by the node's full name when name and namespace are both given, else by ``/**``
(``_create_params_file_from_dict``). The resolution is ``config.sources`` (rcl's and rclpy's
precedence; test_nodes.py checks it against rclpy), and the nodes' own start-up check
(``config.loading.node_config``) must accept every node's command line.
"""

from __future__ import annotations

import sys
import types
from pathlib import Path

import pytest
import yaml
from ros_helpers import ROOT

from dmpc_pitch.config.loading import node_config
from dmpc_pitch.config.sources import ParamSources

UNSPECIFIED_NS = "<node_namespace_unspecified>"


class FakeNode:
    """launch_ros.actions.Node's arguments, and the command line launch_ros would build."""

    made: list[FakeNode] = []

    def __init__(self, *, package, executable, name=None, namespace=None, parameters=(), **_):
        self.package, self.executable, self.name, self.namespace = package, executable, name, namespace
        self.parameters = list(parameters)
        FakeNode.made.append(self)

    def final_name(self) -> str:
        ns = UNSPECIFIED_NS if self.namespace is None else ("/" + self.namespace.strip("/")).rstrip("/")
        return f"{ns}/{self.name}"

    def fully_specified(self) -> bool:
        return self.name is not None and UNSPECIFIED_NS not in self.final_name()

    def ros_args(self, tmp: Path) -> list[str]:
        args = ["--ros-args"]
        if self.name is not None:
            args += ["-r", f"__node:={self.name}"]
        if self.namespace is not None:
            args += ["-r", f"__ns:={self.namespace}"]
        for i, p in enumerate(self.parameters):
            if isinstance(p, dict):
                f = tmp / f"launch_params_{self.name}_{i}.yaml"
                key = self.final_name() if self.fully_specified() else "/**"
                f.write_text(yaml.dump({key: {"ros__parameters": p}}, default_flow_style=False))
                p = f
            args += ["--params-file", str(p)]
        return args


class Config:
    def __init__(self, values):
        self.values = values


def _launch(monkeypatch, tmp_path, **arguments) -> list[FakeNode]:
    """Run the launch file's node function with stub launch modules and these arguments."""
    defaults = dict(controller="dmpc", sim_time="true", duration="50.0", extra_config="", sim_process="false")
    values = {**defaults, **arguments}

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return values[self.name]

    stub = types.SimpleNamespace                      # actions we do not run
    mods = {
        "launch": types.SimpleNamespace(LaunchDescription=list),
        "launch.actions": types.SimpleNamespace(DeclareLaunchArgument=stub, EmitEvent=stub,
                                                OpaqueFunction=stub, RegisterEventHandler=lambda h: h),
        "launch.event_handlers": types.SimpleNamespace(OnProcessExit=stub),
        "launch.events": types.SimpleNamespace(Shutdown=stub),
        "launch.substitutions": types.SimpleNamespace(LaunchConfiguration=LaunchConfiguration),
        "launch_ros": types.SimpleNamespace(),
        "launch_ros.actions": types.SimpleNamespace(Node=FakeNode),
        "ament_index_python.packages": types.SimpleNamespace(
            get_package_share_directory=lambda pkg: str(ROOT)),
    }
    for name, mod in mods.items():
        monkeypatch.setitem(sys.modules, name, mod)
    FakeNode.made = []
    code = compile((ROOT / "launch" / "loop.launch.py").read_text(), "loop.launch.py", "exec")
    ns: dict = {"__name__": "loop_launch"}
    exec(code, ns)
    ns["_nodes"](object())
    return FakeNode.made


@pytest.mark.parametrize("controller", ["dmpc", "compensator"])
def test_every_launch_argument_reaches_its_node(monkeypatch, tmp_path, controller):
    nodes = _launch(monkeypatch, tmp_path, controller=controller, sim_time="false", duration="10.0",
                    extra_config="corner_a0.6_d1.4.yaml")
    by_name = {n.name: n for n in nodes}
    assert "plant" in by_name and (controller if controller == "compensator" else "controller") in by_name
    for n in nodes:
        src = ParamSources.from_ros_args(n.ros_args(tmp_path))
        resolved = src.resolve(n.final_name() if n.fully_specified() else "/" + n.name)
        assert not resolved.shadowed, (n.name, resolved.shadowed)
        values = resolved.plain()
        assert values["use_sim_time"] is False, n.name
        node_config(src, n.name, "/" + n.name)            # the node's own start-up check passes
    plant = ParamSources.from_ros_args(by_name["plant"].ros_args(tmp_path)).resolve("/plant").plain()
    assert plant["duration_s"] == 10.0
    assert plant["CLalpha_factor"] == 0.6 and plant["CLdelta_factor"] == 1.4


def test_sim_process_runs_the_simulator_side_in_one_process(monkeypatch, tmp_path):
    """sim_process:=true: one unnamed simulator process; each of its nodes gets its own
    parameters, the duration reaches the plant, use_sim_time every node."""
    from dmpc_pitch.config.kinds import COMPOSED, loop_nodes

    nodes = _launch(monkeypatch, tmp_path, sim_process="true", sim_time="false", duration="10.0",
                    extra_config="corner_a0.6_d1.4.yaml")
    composed = COMPOSED["simulator"].nodes
    sims = [n for n in nodes if n.executable == "simulator"]
    assert len(sims) == 1 and sims[0].name is None            # no __node remap: three nodes
    assert sorted(n.executable for n in nodes if n.executable != "simulator") == \
        sorted(e for e in loop_nodes("dmpc") if e not in composed)
    args = sims[0].ros_args(tmp_path)
    assert not any(a.startswith("__node:=") for a in args)
    src = ParamSources.from_ros_args(args)
    for name in composed:
        resolved = src.resolve("/" + name)
        assert not resolved.shadowed, (name, resolved.shadowed)
        assert resolved.plain()["use_sim_time"] is False, name
        node_config(src, name, "/" + name)                # each node's own start-up check passes
    plant = src.resolve("/plant").plain()
    assert plant["duration_s"] == 10.0
    assert plant["CLalpha_factor"] == 0.6 and plant["CLdelta_factor"] == 1.4
    assert "duration_s" not in src.resolve("/actuator").plain()


def test_without_a_namespace_the_duration_would_be_lost(monkeypatch, tmp_path):
    """The trap the launch file avoids: dicts under /** lose to the file's plant: section."""
    nodes = _launch(monkeypatch, tmp_path, duration="10.0")
    plant = next(n for n in nodes if n.name == "plant")
    plant.namespace = None
    src = ParamSources.from_ros_args(plant.ros_args(tmp_path))
    resolved = src.resolve("/plant")
    assert resolved.plain()["duration_s"] == 0.0
    assert "duration_s" in resolved.shadowed          # and the node refuses to start so


CASES = {
    "node then later /plant": [("plant", {"x": 1.0}), ("/plant", {"x": 2.0})],
    "/plant then later node": [("/plant", {"x": 2.0}), ("plant", {"x": 1.0})],
    "node then later /**": [("plant", {"x": 1.0}), ("/**", {"x": 3.0})],
    "/** and node in one file, later /**": [("/**", {"y": 0.0}), ("plant", {"x": 1.0}), None,
                                             ("/**", {"x": 3.0})],
    "/** and node in one file, later /plant": [("/**", {"y": 0.0}), ("plant", {"x": 1.0}), None,
                                                ("/plant", {"x": 2.0, "y": 5.0})],
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_emulated_precedence_is_rclpys(tmp_path, case):
    """config.sources resolves a command line as rclpy does (rclpy in this process, own context)."""
    import rclpy
    from rclpy.node import Node

    files, current = [], {}
    for item in [*CASES[case], None]:              # None ends a file
        if item is None:
            if current:
                f = tmp_path / f"f{len(files)}.yaml"
                f.write_text(yaml.dump({k: {"ros__parameters": v} for k, v in current.items()},
                                       sort_keys=False))
                files.append(f)
            current = {}
        else:
            current[item[0]] = item[1]
    args = ["--ros-args", "-r", "__node:=plant"] + [x for f in files for x in ("--params-file", str(f))]
    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=["test", *args])
    try:
        node = Node("plant", context=ctx, automatically_declare_parameters_from_overrides=True)
        got = {n: p.value for n, p in node.get_parameters_by_prefix("").items() if n in ("x", "y")}
        node.destroy_node()
    finally:
        ctx.try_shutdown()
    assert ParamSources.from_ros_args(args).resolve("/plant").plain() == got
