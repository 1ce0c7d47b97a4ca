"""Where the package's files are: the install prefix, config/, the executables.

Through ament_index_python when the package is installed (``colcon build``, the
``ros2 run`` layout), else the source tree.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from .kinds import module_of

PACKAGE = "dmpc_pitch"
#: the checkout (or source tree) the package runs from: the one place the package finds it
SOURCE_ROOT = Path(__file__).resolve().parents[2]
#: the checkout's docs/ (the studies' --docs output: dmpc-pitch envelope, reproduce)
SOURCE_DOCS = SOURCE_ROOT / "docs"


def package_prefix() -> Path | None:
    """The install prefix of dmpc_pitch through the ament index, or None."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    except ImportError:
        return None
    try:
        return Path(get_package_prefix(PACKAGE))
    except (PackageNotFoundError, ValueError, LookupError, OSError):   # OSError: no AMENT_PREFIX_PATH
        return None


def executable(name: str) -> list[str]:
    """Command that runs node ``name``: the installed executable, else ``python -m``."""
    prefix = package_prefix()
    if prefix is not None:
        exe = prefix / "lib" / PACKAGE / name
        if exe.is_file() and os.access(exe, os.X_OK):
            return [str(exe)]
    return [sys.executable, "-m", module_of(name)]


def config_dir() -> Path:
    """``share/dmpc_pitch/config`` of the install, else the source tree's ``config/``."""
    prefix = package_prefix()
    if prefix is not None and (prefix / "share" / PACKAGE / "config").is_dir():
        return prefix / "share" / PACKAGE / "config"
    return SOURCE_ROOT / "config"


def resolve_config(name: str | Path) -> Path:
    """A params file: a path, or a bare name in the package's config/ (FileNotFoundError)."""
    p = Path(name)
    if p.is_file():
        return p.resolve()
    for d in (config_dir(), SOURCE_ROOT / "config"):
        if (d / p.name).is_file() and p.name == str(name):
            return d / p.name
    raise FileNotFoundError(f"--config {name}: no such file (nor in {config_dir()})")
