"""From a validated configuration to the objects it describes: a control law, a Scenario.

The controller nodes, the launcher's checks, the re-run and the tests build their laws
here, so a parameter goes YAML -> ``schema.validate`` -> ``law_from_config`` ->
``core.laws.build_law`` and nowhere else.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..core.laws import ControlLaw, build_law, design_for_rocket
from ..core.params import ActuatorParams, CompensatorParams, DMPCParams, ParameterError, RocketParams
from ..core.reference import ReferenceParams
from ..core.sensor import SensorParams
from .kinds import NODE_KINDS
from .scenario import LoopParams, Scenario
from .schema import DESIGN_MODEL, NONLINEAR, PROFILE, SCHEDULE, ExplicitGainsParams, NodeConfig


def _explicit_design(cfg: NodeConfig):
    """The DMPC design with the explicit gains of ``cfg``, or None if it has none."""
    eg = cfg[ExplicitGainsParams]
    if not eg.explicit_gains:
        return None
    design = design_for_rocket(cfg[DESIGN_MODEL], cfg[DMPCParams], cfg.timing.Ts_s)
    if len(eg.Kxm1) != design.n:
        raise ParameterError(f"Kxm1 = {list(eg.Kxm1)!r}: expected {design.n} numbers "
                             f"(one per state of Gmp)")
    return dataclasses.replace(design, Kd=float(eg.Kd), Kxm1=np.asarray(eg.Kxm1, float))


def law_from_config(cfg: NodeConfig) -> ControlLaw:
    """The control law of a controller node's configuration (explicit gains applied;
    scheduled on the flight condition when ``schedule.enabled``, docs/envelope.md)."""
    law = NODE_KINDS[cfg.node].law
    sp = cfg[SCHEDULE]
    if sp.enabled and law in ("dmpc", "compensator"):
        if law == "dmpc" and cfg[ExplicitGainsParams].explicit_gains:
            raise ParameterError("schedule.enabled: a DMPC with explicit gains cannot be scheduled "
                                 "(its gains are designed at every flight condition)")
        from ..core.scheduling import build_scheduled_law

        return build_scheduled_law(law, cfg.timing.Ts_s, cfg[ActuatorParams].limit_rad, sp,
                                   design_rocket=cfg[DESIGN_MODEL] if law == "dmpc" else None,
                                   dmpc=cfg[DMPCParams] if law == "dmpc" else None,
                                   compensator=cfg[CompensatorParams] if law == "compensator" else None)
    if law == "dmpc":
        return build_law("dmpc", cfg.timing.Ts_s, cfg[ActuatorParams].limit_rad,
                         design_rocket=cfg[DESIGN_MODEL], dmpc=cfg[DMPCParams],
                         design=_explicit_design(cfg))
    if law == "compensator":
        return build_law("compensator", cfg.timing.Ts_s, cfg[ActuatorParams].limit_rad,
                         compensator=cfg[CompensatorParams])
    raise ValueError(f"node {cfg.node!r} runs no control law")


def body_from_config(cfg: NodeConfig):
    """The plant's body block: eq. (1)-(8) along the flight profile when ``profile.enabled``,
    else the linear (eq. (9)-(10)) or nonlinear (eq. (1)-(8)) body at the fixed condition."""
    rocket = cfg[RocketParams]
    if cfg[PROFILE].enabled:
        from ..core.trajectory import TrajectoryBody

        return TrajectoryBody(rocket, cfg[PROFILE], cfg[NONLINEAR])
    if cfg[LoopParams].body == "linear":
        from ..core.body_linear import LinearBody

        return LinearBody(rocket)
    from ..core.body_nonlinear import NonlinearBody

    return NonlinearBody(rocket, cfg[NONLINEAR])


def law_params(cfg: NodeConfig):
    """The law's own parameter set in a controller node's configuration (what ``retune`` takes)."""
    return cfg[DMPCParams] if NODE_KINDS[cfg.node].law == "dmpc" else cfg[CompensatorParams]


def scenario_from_configs(configs: dict[str, NodeConfig], controller: str) -> Scenario:
    """The offline ``Scenario`` a graph configuration reproduces (``controller``: its node)."""
    plant, ctl = configs["plant"], configs[controller]
    t = plant.timing
    for name, cfg in configs.items():
        if cfg.timing != t:
            raise ParameterError(f"{name}: rate_hz / physics_rate_hz = {cfg.timing.rate_hz:g} / "
                                 f"{cfg.timing.physics_rate_hz:g} Hz differ from the plant's "
                                 f"{t.rate_hz:g} / {t.physics_rate_hz:g} Hz (put them under /**)")
    law = NODE_KINDS[controller].law
    common = dict(rocket=plant[RocketParams], actuator=configs["actuator"][ActuatorParams],
                  sensor=configs["sensor"][SensorParams], reference=configs["reference"][ReferenceParams],
                  loop=LoopParams(controller=law, body=plant[LoopParams].body), timing=t,
                  nonlinear_body=plant[NONLINEAR], profile=plant[PROFILE], schedule=ctl[SCHEDULE])
    if law == "dmpc":
        return Scenario(dmpc=ctl[DMPCParams], design_rocket=ctl[DESIGN_MODEL],
                        dmpc_design=_explicit_design(ctl), **common)
    return Scenario(compensator=ctl[CompensatorParams], **common)
