"""The tuned design as a params file: what ``dmpc-pitch run --config``, ``dmpc-pitch simulate
--config`` and ``ros2 run dmpc_pitch <controller> --ros-args --params-file`` take.

The file is the whole loop of the user's files (``config.loading.loop_configs``: plant,
actuator, sensor, controller, reference) with the design's values in the controller's
section, in the layout of the generated ``config/*_nominal.yaml`` (``/**`` for what every
loop node shares, then one section per node).
"""

from __future__ import annotations

from pathlib import Path

from ..config.generate import dump_yaml
from ..config.kinds import CONTROLLER_NODE, loop_nodes
from ..config.loading import loop_configs
from ..config.schema import shared_names
from .search import estimator_fields


def controller_values(kind: str, params: dict) -> dict:
    """The ROS-named values of a design in its controller's section."""
    if kind == "dmpc":
        return {"Tr_s": float(params["Tr_s"]), "H": int(params["H"]),
                "model_error_filter_s": float(params["model_error_filter_s"]),
                "model.CLalpha_factor": float(params["design_CLalpha_factor"]),
                "model.CLdelta_factor": float(params["design_CLdelta_factor"]),
                "model.rho_kg_m3": float(params["design_rho_kg_m3"]),
                "model.u_m_s": float(params["design_u_m_s"]),
                **estimator_fields(params)}
    return {k: float(params[k]) for k in ("Kp", "Kr", "omega_f_rad_s", "zeta_f")}


def tuned_document(files, kind: str, params: dict) -> dict:
    """The ``ros__parameters`` document of the loop of ``files`` with the design ``params``."""
    configs = loop_configs(files, kind)
    node = CONTROLLER_NODE[kind]
    configs[node] = configs[node].replaced(controller_values(kind, params))
    names = shared_names()
    shared = {k: v for k, v in configs["plant"].values().items() if k in names and k != "stats_path"}
    doc = {"/**": {"ros__parameters": _plain(shared)}}
    for n in sorted(loop_nodes(kind), key=lambda n: n != "plant"):
        vals = {k: v for k, v in configs[n].values().items() if k not in names and v != ()}
        doc[n] = {"ros__parameters": _plain(vals)}
    return doc


def _plain(values: dict) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in values.items()}


def write_tuned(path: Path, files, kind: str, params: dict, header_lines: list[str]) -> Path:
    """Write the tuned params file; ``header_lines`` become its leading comment."""
    head = "".join(f"# {line}\n" for line in header_lines)
    body = dump_yaml(tuned_document(files, kind, params))
    body = "".join(line + "\n" for line in body.splitlines() if not line.startswith("#"))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(head + body)
    return path
