"""ROS side of the parameter table: declaration from the specs, run-time changes.

Start-up: the node's command line (``--params-file``, ``-p``) is read with the
precedence ROS 2 applies (``config.sources``) and checked by ``config.loading`` *before*
anything is declared, so a bad value, an unknown name in the node's own section, or a
value that ROS 2 would silently ignore stops the node with one line; names given for
every node (``/**``) that this node does not have are passed over with a debug line.
Then every parameter is declared with its validated value and a descriptor generated
from the spec (description with unit and source, range, read-only unless the spec says
``runtime=True``). Empty lists are declared with an empty typed value, so ``ros2 param
get`` and ``dump`` show them.

Run time: rclpy first refuses read-only parameters, wrong types and values outside the
descriptor's range; the node's callback then validates the change (open bounds,
relations) and lets the node apply it (``apply``) or refuses it with the reason. A
refused change changes nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..config.loading import node_config
from ..config.schema import NodeConfig, ParamEntry, entries
from ..config.sources import ParamSources
from ..core.params import ParameterError, range_text

_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
_ARRAYS = {float: (ParameterType.PARAMETER_DOUBLE_ARRAY, Parameter.Type.DOUBLE_ARRAY),
           str: (ParameterType.PARAMETER_STRING_ARRAY, Parameter.Type.STRING_ARRAY)}


def ros_type(e: ParamEntry) -> int:
    if isinstance(e.field.default, tuple):
        return _ARRAYS[e.field.metadata.get("items", float)][0]
    return _TYPES[type(e.field.default)]


def descriptor(e: ParamEntry, read_only: bool | None = None) -> ParameterDescriptor:
    """ParameterDescriptor of one entry: description with unit, range, read-only flag."""
    m = e.field.metadata
    unit = f" [{m['unit']}]" if m["unit"] else ""
    d = ParameterDescriptor(
        name=e.ros_name, type=ros_type(e),
        description=f"{m['doc']}{unit} ({m['source']})",
        additional_constraints=f"{range_text(e.field)}"
                               + ("; may change at run time" if e.runtime else "; fixed at start"),
        read_only=(not e.runtime) if read_only is None else read_only)
    lo = -math.inf if m["lo"] is None else m["lo"]
    hi = math.inf if m["hi"] is None else m["hi"]
    if d.type == ParameterType.PARAMETER_DOUBLE and (m["lo"] is not None or m["hi"] is not None):
        d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    elif d.type == ParameterType.PARAMETER_INTEGER and m["lo"] is not None and m["hi"] is not None:
        d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    return d


def configure(node: Node, kind: str, args: list[str]) -> NodeConfig:
    """The validated configuration of ``node`` (a node of ``kind``) from its command line
    ``args``; ParameterError (one line) on anything that must stop it."""
    sources = ParamSources.from_ros_args(list(args))
    return node_config(sources, kind, node.get_fully_qualified_name(),
                       passed_over=node.get_logger().debug)


def declare(node: Node, kind: str, cfg: NodeConfig) -> None:
    """Declare every parameter of ``kind`` with its validated value and descriptor."""
    values = cfg.values()
    for name, e in entries(kind).items():
        v = values[name]
        if isinstance(v, tuple):
            ptype = _ARRAYS[e.field.metadata.get("items", float)][1]
            items = [str(x) for x in v] if ptype == Parameter.Type.STRING_ARRAY else [float(x) for x in v]
            if items:
                node.declare_parameter(name, items, descriptor(e), ignore_override=True)
            else:     # rclpy infers no type from [], so: typed, set empty, then the real descriptor
                node.declare_parameter(name, ptype, descriptor(e, read_only=False), ignore_override=True)
                node.set_parameters([Parameter(name, ptype, [])])
                node.set_descriptor(name, descriptor(e))
        else:
            node.declare_parameter(name, v, descriptor(e), ignore_override=True)


def _value(p: Parameter):
    v = p.value
    if p.type_ in (Parameter.Type.DOUBLE_ARRAY, Parameter.Type.INTEGER_ARRAY, Parameter.Type.STRING_ARRAY):
        return tuple(v)
    return v


def integers_as_doubles(kind: str) -> Callable[[list[Parameter]], list[Parameter]]:
    """A pre-set-parameters callback: an integer given for a double parameter (``ros2 param
    set /controller Tr_s 3``: what people type) is that double where it is exact; rclpy
    would refuse it as the wrong type. A list of integers for a list of numbers likewise."""
    table = entries(kind)

    def exact(v) -> bool:
        return isinstance(v, int) and float(v) == v       # Python compares int and float exactly

    def callback(params: list[Parameter]) -> list[Parameter]:
        out = []
        for p in params:
            e = table.get(p.name)
            if e is not None:
                t = ros_type(e)
                if (t == ParameterType.PARAMETER_DOUBLE and p.type_ == Parameter.Type.INTEGER
                        and exact(p.value)):
                    p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
                elif (t == ParameterType.PARAMETER_DOUBLE_ARRAY and p.type_ == Parameter.Type.INTEGER_ARRAY
                      and all(exact(int(v)) for v in p.value)):
                    p = Parameter(p.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in p.value])
            out.append(p)
        return out

    return callback


def runtime_callback(kind: str, get_cfg: Callable[[], NodeConfig],
                     apply: Callable[[NodeConfig, dict], None]):
    """An on-set-parameters callback: validation, then ``apply(new_cfg, changes)``.

    ``apply`` may raise ParameterError (or ValueError) to refuse; otherwise the change
    is committed by the caller's ``apply``.
    """
    table = entries(kind)

    def callback(params: list[Parameter]) -> SetParametersResult:
        changes = {p.name: _value(p) for p in params if p.name in table}
        if not changes:
            return SetParametersResult(successful=True)
        fixed = [n for n in changes if not table[n].runtime]
        if fixed:
            return SetParametersResult(successful=False,
                                       reason=f"{', '.join(fixed)}: fixed at start (restart the node)")
        try:
            new = get_cfg().replaced(changes)
            apply(new, changes)
        except (ParameterError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc).splitlines()[0])
        return SetParametersResult(successful=True)

    return callback
