"""The pitch control laws behind one interface, and the one way to build them.

Every law (``core.dmpc.DMPC``, ``core.compensator.Compensator``) is a ``ControlLaw``:
one sample of telemetry in, one fin command out, designed for the loop's Ts; the
supervisor, the nodes, the offline and batch simulators and the re-run only use this.

    step(t_ns, ref_rad, pitch_rad, rate_rad_s) -> command_rad    within +-limit_rad;
                                        LawInputError (core.linear_law) on a non-finite input
    applied(u_rad)                      the input actually applied after the last step
    restart(u_rad, pitch_rad, rate_rad_s)  bumpless re-initialisation at a past input
    retune(params)                      run-time change of the law's own parameters
    internals() -> dict                 the state, for logging

The DMPC is designed on the body model of Sec. 3.1 (Theta/delta_a = Grb(s)/s, no
actuator or sensor dynamics, delay handled by eq. (19)); the compensator is eq. (23).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from .body_linear import body_pitch_tf
from .compensator import Compensator
from .dmpc import DMPC, DMPCDesign, design_dmpc
from .params import CompensatorParams, DMPCParams, RocketParams

#: the laws by name ('dmpc', 'compensator')
KINDS = ("dmpc", "compensator")


@runtime_checkable
class ControlLaw(Protocol):
    """What the supervisor and the simulators need of a control law (module doc)."""

    limit_rad: float
    u_rad: float

    @property
    def Ts_s(self) -> float: ...

    def step(self, t_ns: int, ref_rad: float, pitch_rad: float, rate_rad_s: float) -> float: ...

    def applied(self, u_rad: float) -> None: ...

    def restart(self, u_rad: float = 0.0, pitch_rad: float = 0.0, rate_rad_s: float = 0.0) -> None: ...

    def retune(self, params) -> None: ...

    def internals(self) -> dict: ...


def design_for_rocket(rocket: RocketParams, p: DMPCParams, Ts_s: float) -> DMPCDesign:
    """DMPC design for the rocket body model at the sampling time ``Ts_s``, Sec. 3.1."""
    return design_dmpc(*body_pitch_tf(rocket), p, Ts_s)


def build_law(kind: str, Ts_s: float, limit_rad: float, *, design_rocket: RocketParams | None = None,
              dmpc: DMPCParams | None = None, compensator: CompensatorParams | None = None,
              design: DMPCDesign | None = None) -> ControlLaw:
    """A law of ``kind`` at the loop's sampling time ``Ts_s`` with the fin limit ``limit_rad``.

    DMPC: designed on ``design_rocket`` (default the nominal rocket) with ``dmpc``, or
    from a given ``design`` (explicit gains; it cannot be retuned from Tr then).
    """
    if kind == "dmpc":
        p = dmpc or DMPCParams()
        if design is None:
            return DMPC(design_for_rocket(design_rocket or RocketParams(), p, Ts_s), limit_rad, p)
        return DMPC(design, limit_rad, None)
    if kind == "compensator":
        return Compensator(compensator or CompensatorParams(), Ts_s, limit_rad)
    raise ValueError(f"controller = {kind!r}: expected one of {', '.join(KINDS)}")
