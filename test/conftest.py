import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from graph_harness import TOOLS_PENDING, Graph


def pytest_collection_modifyitems(config, items):
    """While ``./hopper test`` installs the ROS 2 command line tools beside the tests
    (graph_harness.ros2_tools), the tests that need them go last: a worker that came to them
    early waited for the install, idle (24 s in a fresh clone). Every xdist worker orders its
    collection alike, so their collections stay the same."""
    if os.environ.get(TOOLS_PENDING):
        items.sort(key=lambda item: item.get_closest_marker("ros2_tools") is not None)


@pytest.fixture
def graph(tmp_path):
    g = Graph(tmp_path)
    yield g
    codes = g.close()
    g.exit_codes = codes
