"""controller: the DMPC of eq. (13)-(22) as a node (executable ``controller``).

The gains are computed at start-up from the model parameters (``model.*``: the rocket the
DMPC is designed on, Sec. 3.1) and logged (Kd, Kxm1, g0); ``explicit_gains`` replaces
Kd and Kxm1 by given values. At run time ``Tr_s`` may change: Kd is recomputed
(eq. (20)) and the internal model states are kept, so the law continues from where it
is (no reset, no bump from the models). So may the estimator (``estimator``,
``estimator_*``, core/estimator.py): its gains are redesigned, the states kept.
"""

from __future__ import annotations

import cmath
import sys

from ..config.schema import ExplicitGainsParams, NodeConfig
from ..core.params import DMPCParams
from .base import run
from .pitch_control import PitchControlNode


class DMPCNode(PitchControlNode):
    def __init__(self, args: list[str]):
        super().__init__("controller", args)
        self.log_gains("designed" if not self.config[ExplicitGainsParams].explicit_gains else "explicit")

    def log_gains(self, how: str) -> None:
        d, p = self.law.design, self.config[DMPCParams]
        est = d.estimator
        if est is None:
            est_text = "estimator none"
        else:
            s = [cmath.log(complex(z)) / d.Ts_s for z in est.poles]
            est_text = (f"estimator {est.mode}, poles s = "
                        + ", ".join(f"{v.real:.3g}{v.imag:+.3g}j" for v in s))
        self.get_logger().info(
            f"DMPC gains ({how}, H = {d.H}, Tr = {p.Tr_s:g} s, ar = {d.ar:.6f}): "
            f"Kd = {d.Kd:.6g}, Kxm1 = [{', '.join(f'{v:.6g}' for v in d.Kxm1)}], g0 = {d.g0:.6g}; {est_text}")

    def apply_runtime(self, new: NodeConfig, changes: dict) -> None:
        super().apply_runtime(new, changes)
        self.config = new
        self.log_gains("redesigned at run time")


def main(args: list[str] | None = None) -> int:
    return run(DMPCNode, "controller", args)


if __name__ == "__main__":
    sys.exit(main())
