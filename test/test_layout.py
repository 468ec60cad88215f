"""Every node executable is where ``ros2 run`` looks, and every package is in the ament index."""

import os

import pytest
from ament_index_python.packages import get_package_prefix, get_packages_with_prefixes
from graph_harness import executable

NODES = [("hopper_sim", "plant"), ("hopper_control", "estimator"),
         ("hopper_control", "controller"), ("hopper_bag", "recorder"),
         ("hopper_hw", "driver"), ("hopper_hw", "emulator"), ("hopper_bringup", "graph")]


@pytest.mark.parametrize("pkg", ["hopper_msgs", "hopper_sim", "hopper_control",
                                 "hopper_bringup", "hopper_bag", "hopper_hw"])
def test_package_in_ament_index(pkg):
    assert pkg in get_packages_with_prefixes()
    assert os.path.isfile(os.path.join(get_package_prefix(pkg), "share", pkg, "package.xml"))


@pytest.mark.parametrize("pkg,exe", NODES)
def test_executable_where_ros2_run_looks(pkg, exe):
    path = executable(pkg, exe)
    assert path == __import__("pathlib").Path(get_package_prefix(pkg)) / "lib" / pkg / exe
    assert path.is_file() and os.access(path, os.X_OK)
