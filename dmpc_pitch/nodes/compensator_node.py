"""compensator: the classical compensator of eq. (23)-(24) as a node.

Same node as the DMPC controller (``pitch_control``). At run time ``Kp`` and ``Kr`` may
change; the rate filter Gf keeps its state (``core.compensator.Compensator.retune``).
"""

from __future__ import annotations

import sys

from ..core.params import CompensatorParams
from .base import run
from .pitch_control import PitchControlNode


class CompensatorNode(PitchControlNode):
    def __init__(self, args: list[str]):
        super().__init__("compensator", args)
        p = self.config[CompensatorParams]
        self.get_logger().info(f"compensator: Kp = {p.Kp:g}, Kr = {p.Kr:g}, wf = {p.omega_f_rad_s:g} rad/s, "
                               f"zf = {p.zeta_f:g}, {p.discretization}")


def main(args: list[str] | None = None) -> int:
    return run(CompensatorNode, "compensator", args)


if __name__ == "__main__":
    sys.exit(main())
