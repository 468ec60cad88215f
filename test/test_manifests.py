"""Every package's manifest declares what its code imports, and nothing of the workspace it does
not use (rosdep and ``colcon build --packages-up-to`` read the manifests, not the code)."""

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
# Python modules -> rosdep keys (ROS packages import under their own names)
ROSDEP = {"numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml",
          "serial": "python3-serial", "can": "python3-can", "matplotlib": "python3-matplotlib",
          "numba": "python3-numba", "mcap": "python3-mcap", "mcap_ros2": "python3-mcap-ros2",
          "dask": "python3-dask", "distributed": "python3-distributed",
          "foxglove": "python3-foxglove-sdk-pip", "threadpoolctl": "python3-threadpoolctl"}
MODULE_PATH = re.compile(r"^hopper_\w+(\.\w+)+(:\w+)?$")  # a module named to be imported later
PACKAGES = sorted(p.parent.name for p in SRC.glob("*/package.xml")
                  if (p.parent / p.parent.name).is_dir())


def _imports(pkg: str) -> set[str]:
    """Top-level modules imported by the package's own code (not its tests)."""
    found: set[str] = set()
    for path in (SRC / pkg / pkg).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                found.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
            elif (isinstance(node, ast.Constant) and isinstance(node.value, str)
                  and MODULE_PATH.match(node.value)):  # "hopper_x.mod" for importlib
                found.add(node.value.split(".")[0])
    return {m for m in found if m not in sys.stdlib_module_names and m != pkg}


def _declared(pkg: str) -> set[str]:
    root = ET.parse(SRC / pkg / "package.xml").getroot()
    return {e.text.strip() for tag in ("depend", "exec_depend") for e in root.iter(tag)}


def _started(pkg: str) -> set[str]:
    """Packages whose executables ``pkg`` starts (the launcher: the graph's nodes)."""
    if pkg != "hopper_bringup":
        return set()
    from hopper_bringup.launcher import NODES, PLANTS

    return {p for p, _exe in [*NODES, *PLANTS.values()]} | {"hopper_bag"}


@pytest.mark.parametrize("pkg", PACKAGES)
def test_the_manifest_declares_every_import(pkg):
    needed = {ROSDEP.get(m, m) for m in _imports(pkg)} | _started(pkg)
    missing = sorted(needed - _declared(pkg))
    assert not missing, f"{pkg}/package.xml lacks <exec_depend> {missing}"


@pytest.mark.parametrize("pkg", PACKAGES)
def test_the_manifest_declares_no_unused_hopper_package(pkg):
    unused = sorted(d for d in _declared(pkg) - _imports(pkg) - _started(pkg)
                    if d.startswith("hopper_") and d != "hopper_msgs")
    assert not unused, f"{pkg}/package.xml declares {unused}, which its code does not import"
