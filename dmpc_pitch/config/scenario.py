"""The description of one offline closed-loop run (``sim.closed_loop``, ``sim.batch``).

A ``Scenario`` holds every parameter set of the loop; ``build.scenario_from_configs``
makes the one a node-graph configuration reproduces.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..core.flight_condition import ScheduleParams
from ..core.params import (
    ActuatorParams,
    CompensatorParams,
    DMPCParams,
    Params,
    RocketParams,
    SensorParams,
    TimingParams,
    spec,
)
from ..core.reference import ReferenceParams
from ..core.trajectory import FlightProfileParams

#: the offline reference runs the physics at 1 kHz (the graph's default is 400 Hz)
OFFLINE_TIMING = TimingParams(physics_rate_hz=1000.0)


@dataclass(frozen=True)
class LoopParams(Params):
    """Which controller closes the loop and which body model it flies."""

    controller: str = spec("dmpc", "", "Sec. 4", "controller closing the loop",
                           choices=("dmpc", "compensator"))
    body: str = spec("linear", "", "eq. (1)-(10)", "body model", choices=("linear", "nonlinear"))


@dataclass(frozen=True)
class Scenario:
    """Everything one closed-loop run needs."""

    rocket: RocketParams = RocketParams()
    actuator: ActuatorParams = ActuatorParams()
    sensor: SensorParams = SensorParams()
    dmpc: DMPCParams = DMPCParams()
    compensator: CompensatorParams = CompensatorParams()
    reference: ReferenceParams = ReferenceParams()
    loop: LoopParams = LoopParams()
    timing: TimingParams = OFFLINE_TIMING
    #: model the DMPC is designed on (None: the nominal rocket, factors 1)
    design_rocket: RocketParams | None = None
    #: options of the nonlinear body (gravity, thrust...; None: its defaults)
    nonlinear_body: object | None = None
    #: explicit DMPC design (gains given instead of computed; None: designed)
    dmpc_design: object | None = None
    #: the flight profile the body flies (off: the fixed flight condition of ``rocket``)
    profile: FlightProfileParams = FlightProfileParams()
    #: scheduling of the law on the measured flight condition (off: fixed gains, the paper's)
    schedule: ScheduleParams = ScheduleParams()

    def with_(self, **changes) -> Scenario:
        return dataclasses.replace(self, **changes)

    @property
    def Ts_s(self) -> float:
        return self.timing.Ts_s

    @property
    def limit_rad(self) -> float:
        return self.actuator.limit_rad

    def nominal_design_rocket(self) -> RocketParams:
        """The rocket the DMPC is designed on."""
        return self.design_rocket or self.rocket.varied(1.0, 1.0)

    def law(self):
        """The scenario's control law (``core.laws.build_law``; scheduled on the flight
        condition when ``schedule.enabled``, ``core.scheduling.build_scheduled_law``)."""
        from ..core.laws import build_law

        if self.schedule.enabled:
            from ..core.scheduling import build_scheduled_law

            return build_scheduled_law(self.loop.controller, self.Ts_s, self.limit_rad, self.schedule,
                                       design_rocket=self.nominal_design_rocket(), dmpc=self.dmpc,
                                       compensator=self.compensator)
        return build_law(self.loop.controller, self.Ts_s, self.limit_rad,
                         design_rocket=self.nominal_design_rocket(), dmpc=self.dmpc,
                         compensator=self.compensator, design=self.dmpc_design)
