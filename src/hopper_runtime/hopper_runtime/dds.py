"""The DDS settings of the graph's processes: Fast DDS's defaults with two timings shortened
(``fastdds.xml`` beside this module says which and why).

Fast DDS reads its XML profiles once, when the process creates its first participant, from the
file that ``FASTRTPS_DEFAULT_PROFILES_FILE`` names. :func:`use_profile` points it at this
package's file unless the variable names one already (a user's own file wins), and the child
processes that a launcher starts inherit it. Another RMW than Fast DDS ignores the variable."""

from __future__ import annotations

import os
from pathlib import Path

PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
PROFILES = Path(__file__).with_name("fastdds.xml")


def use_profile() -> str:
    """Have this process (and the processes it starts) read :data:`PROFILES`, unless
    :data:`PROFILES_ENV` is set already; call it before the first ``rclpy.init``. Return the
    file in use."""
    return os.environ.setdefault(PROFILES_ENV, str(PROFILES))
