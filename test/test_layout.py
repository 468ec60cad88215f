"""Every node executable is where ``ros2 run`` looks, and every package is in the ament index."""

import os

import pytest
from ament_index_python.packages import get_package_prefix, get_packages_with_prefixes
from graph_harness import executable

NODES = [("hopper_sim", "plant"), ("hopper_control", "estimator"),
         ("hopper_control", "controller"), ("hopper_bag", "recorder"),
         ("hopper_hw", "driver"), ("hopper_hw", "emulator"), ("hopper_bringup", "graph")]


@pytest.mark.parametrize("pkg", ["hopper_msgs", "hopper_runtime", "hopper_sim", "hopper_control",
                                 "hopper_bringup", "hopper_bag", "hopper_hw", "hopper_ident",
                                 "hopper_design"])
def test_package_in_ament_index(pkg):
    assert pkg in get_packages_with_prefixes()
    assert os.path.isfile(os.path.join(get_package_prefix(pkg), "share", pkg, "package.xml"))


@pytest.mark.parametrize("pkg,exe", NODES)
def test_executable_where_ros2_run_looks(pkg, exe):
    """``ros2 run PKG EXE`` runs PREFIX/lib/PKG/EXE: there is an executable console script
    there, and it is the package's own entry point of that name."""
    path = executable(pkg, exe)
    assert path.is_file() and os.access(path, os.X_OK), path
    head = path.read_text().splitlines()[:3]
    assert any(f"'console_scripts','{exe}'" in line for line in head), head
    assert any(f"'{pkg.replace('_', '-')}==" in line for line in head), head
