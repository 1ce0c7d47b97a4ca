"""ament_python package definition of dmpc_pitch."""

import importlib.util
import sys
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

package_name = "dmpc_pitch"


def _node_entry_points() -> dict:
    """ros2 run dmpc_pitch <exe>: one executable per node kind (dmpc_pitch/config/kinds.py,
    read without importing the package and its dependencies)."""
    path = Path(__file__).resolve().parent / "dmpc_pitch" / "config" / "kinds.py"
    spec = importlib.util.spec_from_file_location("_dmpc_pitch_kinds", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod          # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod.entry_points()


NODES = _node_entry_points()
TOOLS = {
    "dmpc-pitch": "dmpc_pitch.cli:main",
    "launch_loop": "dmpc_pitch.launcher:main",
    "analyze": "dmpc_pitch.cli:analyze",
}

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
        ("share/" + package_name + "/layouts", glob("layouts/*.json") + glob("layouts/*.xml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="dmpc_pitch developers",
    maintainer_email="dmpc-pitch@example.com",
    description="DMPC pitch control of a winged rocket: core, ROS 2 nodes, MCAP tools",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [f"{k} = {v}" for k, v in {**NODES, **TOOLS}.items()],
    },
)
