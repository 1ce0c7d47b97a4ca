"""A node's configuration from the parameter sources of its command line.

The rule (the nodes and the launcher apply the same one):

- names a node does not have are refused when they are given for it (its own section,
  ``-p node:name:=v``); given for every node (``/**``, a plain ``-p name:=v``) they
  belong to other nodes and are passed over (the caller may log them);
- a value that ROS 2's precedence gives no effect (``sources.Resolved.shadowed``) is
  refused, naming both places, instead of starting with the other value;
- the rest is validated by the parameter classes (``schema.validate``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from ..core.params import ParameterError
from .kinds import CONTROLLER_NODE, DEFAULT_CONFIG, loop_nodes
from .schema import NodeConfig, entries, validate
from .sources import ParamSources, Resolved, parse_value, shadow_error

#: names rclpy itself declares (not in the parameter tables)
BUILTIN = ("use_sim_time", "start_type_description_service")


def values_for_node(resolved: Resolved, node: str,
                    passed_over: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The ROS-named values ``node`` takes from ``resolved`` (rule in the module doc)."""
    table = entries(node)
    out = {}
    for name, e in resolved.values.items():
        if name in BUILTIN or name.startswith("qos_overrides."):
            continue
        if name not in table:
            if e.wildcard:
                if passed_over is not None:
                    passed_over(f"{name} (from {e.where()}) is not a parameter of {node}; passed over")
                continue
            raise ParameterError(f"unknown parameter {name} (from {e.where()}); this node has: "
                                 f"{', '.join(sorted(table))}")
        if name in resolved.shadowed:
            raise ParameterError(shadow_error(name, *resolved.shadowed[name]))
        out[name] = e.value
    return out


def node_config(sources: ParamSources, node: str, node_fqn: str | None = None,
                passed_over: Callable[[str], None] | None = None) -> NodeConfig:
    """Validated configuration of ``node`` (FQN default '/<node>'); ParameterError (one line)."""
    resolved = sources.resolve(node_fqn or "/" + node)
    values = values_for_node(resolved, node, passed_over)
    try:
        return validate(node, values)
    except ParameterError as exc:
        raise ParameterError(_with_source(str(exc), resolved)) from None


def _with_source(text: str, resolved: Resolved) -> str:
    """Add where the value came from to a validation error that names a parameter."""
    name = text.split(" = ", 1)[0].strip()
    e = resolved.values.get(name)
    return f"{text} (from {e.where()})" if e is not None and " = " in text else text


def loop_sources(files: Iterable[str | Path], overrides: dict[str, dict[str, Any]] | None = None,
                 shared: dict[str, Any] | None = None) -> ParamSources:
    """Sources of a launcher run: the params files in order, then the options given for
    every node (``shared``), then each node's own (``overrides[node]``)."""
    src = ParamSources()
    for f in files:
        src.add_file(f)
    for name, value in (shared or {}).items():
        src.add_value("/**", name, value, f"option {name}")
    for node, vals in (overrides or {}).items():
        for name, value in vals.items():
            src.add_value(node, name, value, f"--param {node}:{name}")
    return src


def loop_configs(files: Iterable[str | Path], law: str, overrides: dict[str, dict[str, Any]] | None = None,
                 shared: dict[str, Any] | None = None) -> dict[str, NodeConfig]:
    """Every loop node's configuration for the control law ``law``; ParameterError names the node
    (also a node of ``overrides`` that is not in the loop: a misspelt name is not ignored)."""
    from .kinds import NODE_KINDS

    nodes = loop_nodes(law)
    for node in overrides or {}:
        if node not in nodes:
            where = "is not in this run" if node in NODE_KINDS else "is not a node of the package"
            raise ParameterError(f"node {node!r} {where} (the {law} loop runs: {', '.join(nodes)})")
    src = loop_sources(files, overrides, shared)
    out = {}
    for node in loop_nodes(law):
        try:
            out[node] = node_config(src, node)
        except ParameterError as exc:
            raise ParameterError(f"{node}: {exc}") from None
    check_loop(out, law)
    return out


def check_loop(out: dict[str, NodeConfig], law: str) -> None:
    """Relations between the loop's nodes: one Ts, one fin limit, an Imu fast enough."""
    from ..core.params import ActuatorParams
    from .schema import TELEMETRY, ImuParams

    t = out["plant"].timing
    for node, cfg in out.items():           # the sample time has one owner: every node agrees
        if cfg.timing != t:
            raise ParameterError(f"{node}: rate_hz / physics_rate_hz = {cfg.timing.rate_hz:g} / "
                                 f"{cfg.timing.physics_rate_hz:g} Hz, the plant's {t.rate_hz:g} / "
                                 f"{t.physics_rate_hz:g} Hz: every node runs on the same Ts (set them "
                                 "under /** or with --physics-rate)")
    ctl = CONTROLLER_NODE[law]
    lim_a, lim_c = out["actuator"][ActuatorParams].limit_rad, out[ctl][ActuatorParams].limit_rad
    if lim_a != lim_c:
        raise ParameterError(f"{ctl}: limit_rad = {lim_c!r}, the actuator's {lim_a!r}: the controller's "
                             "internal models must see the fin limit the actuator applies (set both)")
    imu, low = out["sensor"][ImuParams].imu_rate_hz, out[ctl][TELEMETRY].min_rate_hz
    if imu < low:
        raise ParameterError(f"sensor: imu_rate_hz = {imu!r} is below the {ctl}'s telemetry.min_rate_hz "
                             f"= {low!r}: the controller would keep the fins at the safe value")


def check_lockstep_imu(imu_rate_hz: float, Ts_ns: int) -> None:
    """Sim time: the k-th fin command stands for t_k, so each law tick's sample must be at
    t_k: the Imu period a multiple or a divisor of Ts (ParameterError otherwise)."""
    period = int(round(1e9 / imu_rate_hz))
    if period % Ts_ns and Ts_ns % period:
        raise ParameterError(f"sensor: imu_rate_hz = {imu_rate_hz!r}: in sim time the Imu period "
                             f"{period * 1e-6:g} ms must be a multiple or a divisor of Ts = "
                             f"{Ts_ns * 1e-6:g} ms (the lockstep stands the k-th command for t_k)")


def laws_named(sources: ParamSources) -> set[str]:
    """The control laws whose controller node has a section (or ``-p node:``) in ``sources``."""
    by_node = {node: law for law, node in CONTROLLER_NODE.items()}
    return {by_node[e.key.lstrip("/")] for e in sources.entries if e.key.lstrip("/") in by_node}


def choose_law(files: Iterable[str | Path], law: str | None) -> str:
    """The control law of a run: ``law`` if given (refused if the files configure only the
    other controller), else the one controller the files configure (default 'dmpc')."""
    src = ParamSources()
    for f in files:
        src.add_file(f)
    named = laws_named(src)
    if law is None:
        if len(named) > 1:
            raise ParameterError(f"the params files configure both controllers ({', '.join(sorted(named))}); "
                                 "choose one with --controller")
        return next(iter(named)) if named else "dmpc"
    if named and law not in named:
        other = next(iter(named))
        raise ParameterError(f"--controller {law}: the params files configure the {other} "
                             f"({CONTROLLER_NODE[other]}: section), not the {law} "
                             f"({DEFAULT_CONFIG[law]} is its nominal file)")
    return law


def parse_param_option(text: str) -> tuple[str, str, Any]:
    """``NODE:NAME:=VALUE`` (a launcher ``--param``) -> (node, name, value typed as rcl types it)."""
    import re

    m = re.fullmatch(r"([A-Za-z_][\w]*):([\w.]+):=(.*)", text)
    if not m:
        raise ParameterError(f"--param {text!r}: expected NODE:NAME:=VALUE, e.g. plant:CLalpha_factor:=0.6")
    return m.group(1), m.group(2), parse_value(m.group(3))
