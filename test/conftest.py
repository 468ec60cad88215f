import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from graph_harness import Graph


@pytest.fixture
def graph(tmp_path):
    g = Graph(tmp_path)
    yield g
    codes = g.close()
    g.exit_codes = codes
