"""The layers of docs/architecture.md: what may import what, and no private reaches."""

import ast
from pathlib import Path

import pytest
from checkout import ROOT

PKG = ROOT / "dmpc_pitch"

#: layer -> the package's layers it may import (besides itself); docs/architecture.md
ALLOWED = {
    "core": set(),
    "config": {"core"},
    "timing": {"core"},
    "sim": {"core", "config"},
    "analysis": {"core", "config", "timing"},
    "nodes": {"core", "config", "timing"},
    "bag": {"core", "config", "timing", "analysis", "nodes"},
    "repro": {"core", "config", "sim", "analysis"},
    "tune": {"core", "config", "sim", "analysis", "repro"},
}
TOOLS = {"bench", "<top>"}          # cli.py, launcher.py, demo.py, bench_cli.py, bench/: anything
ROS = ("rclpy", "std_msgs", "sensor_msgs", "rosgraph_msgs", "diagnostic_msgs", "rcl_interfaces",
       "builtin_interfaces")
#: the one module that may import rclpy's implementation (the rcl wait set and its errors)
RCLPY_PRIVATE_OWNER = "dmpc_pitch/nodes/spin.py"
#: parts of an rclpy import path that are its implementation, not its API
RCLPY_PRIVATE_PARTS = ("impl", "rclpy_implementation")


def modules():
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG)
        layer = rel.parts[0] if len(rel.parts) > 1 else "<top>"
        yield path, layer, ast.parse(path.read_text())


def package_imports(path: Path, tree) -> list[tuple[int, str]]:
    """(line, imported dmpc_pitch subpackage or module) of every import of the package."""
    out = []
    rel_parts = path.relative_to(PKG).parts
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:                                   # relative: resolve against the file
                base = list(rel_parts[:-1])[: len(rel_parts) - node.level]
                target = base + (node.module.split(".") if node.module else [])
            elif node.module and node.module.startswith("dmpc_pitch"):
                target = node.module.split(".")[1:]
            else:
                continue
            names = [a.name for a in node.names]
            out.append((node.lineno, target[0] if target else names[0]))
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("dmpc_pitch."):
                    out.append((node.lineno, a.name.split(".")[1]))
    return out


def layer_of(name: str) -> str:
    return name if name in ALLOWED or name == "bench" else "<top>"


def test_no_upward_or_sideways_imports():
    bad = []
    for path, layer, tree in modules():
        if layer in TOOLS:
            continue
        for line, target in package_imports(path, tree):
            t = layer_of(target.removesuffix(".py"))
            if t != layer and t not in ALLOWED[layer]:
                bad.append(f"{path.relative_to(ROOT)}:{line}: {layer} imports {target}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("layer", ["core", "config", "timing", "sim", "analysis", "repro"])
def test_ros_free_layers_never_import_ros(layer):
    bad = []
    for path, lay, tree in modules():
        if lay != layer:
            continue
        for node in ast.walk(tree):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else []
            bad += [f"{path.relative_to(ROOT)}:{node.lineno}: {n}" for n in names if n.split(".")[0] in ROS]
    assert not bad, "\n".join(bad)


def test_no_private_attribute_of_another_object_is_read():
    """``x._name`` only on self / cls (rclpy's own objects excepted where its API has no
    public way: none are read here)."""
    bad = []
    for path, _layer, tree in modules():
        for node in ast.walk(tree):
            private = node.attr.startswith("_") and not node.attr.startswith("__") \
                if isinstance(node, ast.Attribute) else False
            if private:
                v = node.value
                if isinstance(v, ast.Name) and v.id in ("self", "cls", "os", "sys"):
                    continue                                 # own attributes; os._exit
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: .{node.attr}")
    assert not bad, "\n".join(bad)


def private_rclpy_imports(tree) -> list[tuple[int, str]]:
    """(line, dotted name) of every import of rclpy's implementation (a module or name that
    starts with '_' or is in RCLPY_PRIVATE_PARTS), whatever it is bound to."""
    def private(parts: list[str]) -> bool:
        return parts[0] == "rclpy" and any(p.startswith("_") or p in RCLPY_PRIVATE_PARTS for p in parts[1:])

    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and not node.level and node.module:
            out += [(node.lineno, f"{node.module}.{a.name}") for a in node.names
                    if private(node.module.split(".") + [a.name])]
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if private(a.name.split("."))]
    return out


def test_rclpy_implementation_is_imported_by_one_module_only():
    """An import of rclpy's implementation under an alias (``... as _rclpy``) slips past the
    attribute check above (``_rclpy.WaitSet`` reads a public name): only
    RCLPY_PRIVATE_OWNER may make one."""
    bad, owner = [], []
    for path, _layer, tree in modules():
        rel = path.relative_to(ROOT).as_posix()
        found = private_rclpy_imports(tree)
        if rel == RCLPY_PRIVATE_OWNER:
            owner += found
        else:
            bad += [f"{rel}:{line}: {name}" for line, name in found]
    assert not bad, "\n".join(bad)
    assert owner, f"{RCLPY_PRIVATE_OWNER} no longer imports rclpy's implementation: update the test"


def test_the_private_import_check_sees_aliases():
    src = ("from rclpy.impl.implementation_singleton import rclpy_implementation as x\n"
           "import rclpy._rclpy_pybind11 as y\nfrom rclpy import _rclpy_pybind11\n"
           "from rclpy.node import Node\nimport rclpy\n")
    assert [n for _, n in private_rclpy_imports(ast.parse(src))] == [
        "rclpy.impl.implementation_singleton.rclpy_implementation", "rclpy._rclpy_pybind11",
        "rclpy._rclpy_pybind11"]
