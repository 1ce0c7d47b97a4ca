"""The controller a log is analysed or re-run with, built as the controller node builds it.

The same YAML files and ``NAME:=VALUE`` overrides of the controller node (``config.build``):
its law, its loop's Scenario (fin limit, Ts), and the telemetry and safety parameters its
Supervisor runs with.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..config.kinds import CONTROLLER_NODE, DEFAULT_CONFIG
from ..core.supervisor import SupervisorParams
from ..core.telemetry import TelemetryParams
from .log import LogError


@dataclass
class ControllerSetup:
    """A controller node's law and parameters, for use on recorded telemetry."""

    controller: str                     # 'dmpc' | 'compensator'
    law: object                         # core.laws.ControlLaw
    scenario: object                    # config.scenario.Scenario of its loop
    supervisor: SupervisorParams
    telemetry: TelemetryParams
    files: list                         # the params files used

    @property
    def limit_rad(self) -> float:
        return self.scenario.actuator.limit_rad

    @property
    def Ts_s(self) -> float:
        return self.scenario.timing.Ts_s


def build_controller(controller: str, config: list[str] | None = None,
                     params: dict | None = None) -> ControllerSetup:
    """The controller node's configuration for ``controller``; LogError with one line."""
    from ..config.build import law_from_config, scenario_from_configs
    from ..config.loading import loop_configs
    from ..config.paths import resolve_config
    from ..core.params import ParameterError

    if controller not in CONTROLLER_NODE:
        raise LogError(f"controller = {controller!r}: expected 'dmpc' or 'compensator'")
    exe = CONTROLLER_NODE[controller]
    try:
        files = [resolve_config(c) for c in (config or [DEFAULT_CONFIG[controller]])]
        cfgs = loop_configs(files, controller, {exe: dict(params)} if params else None)
        sc = scenario_from_configs(cfgs, exe)
        law = law_from_config(cfgs[exe])
    except (ParameterError, OSError, ValueError) as exc:
        raise LogError(str(exc)) from None
    from ..config.schema import SAFETY, TELEMETRY

    cfg = cfgs[exe]
    return ControllerSetup(controller, law, sc, cfg[SAFETY], cfg[TELEMETRY],
                           [str(f) for f in files])
