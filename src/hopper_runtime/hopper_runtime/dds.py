"""The DDS settings of the graph's processes: UDP on the loopback interface without Fast DDS's
shared-memory transport, and two timings shortened (``fastdds.xml`` beside this module says
which and why).

Fast DDS reads its XML profiles once, when the process creates its first participant, from the
file that ``FASTRTPS_DEFAULT_PROFILES_FILE`` names. :func:`use_profile` points it at this
package's file unless the variable names one already (a user's own file wins), and the child
processes that a launcher starts inherit it. Another RMW than Fast DDS ignores the variable.

ROS's LOCALHOST discovery range has rmw_fastrtps replace a profile's transports with its own
shared-memory and UDP ones, so under this file a process that was asked for LOCALHOST uses
SUBNET instead: the file's transport reaches this host only, as LOCALHOST does. The same goes
for the deprecated ``ROS_LOCALHOST_ONLY=1``, which rcl turns into the LOCALHOST range whatever
the range variable says."""

from __future__ import annotations

import os
from pathlib import Path

PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
PROFILES = Path(__file__).with_name("fastdds.xml")
RANGE_ENV = "ROS_AUTOMATIC_DISCOVERY_RANGE"
LOCALHOST_ONLY_ENV = "ROS_LOCALHOST_ONLY"


def local_range() -> str:
    """The discovery range that keeps a graph on this host with the profile this process would
    use: SUBNET under this package's file (its transport is the loopback interface), LOCALHOST
    under a file of the user's."""
    ours = os.environ.get(PROFILES_ENV, str(PROFILES)) == str(PROFILES)
    return "SUBNET" if ours else "LOCALHOST"


def use_profile() -> str:
    """Have this process (and the processes it starts) read :data:`PROFILES`, unless
    :data:`PROFILES_ENV` is set already, and under that file take a LOCALHOST discovery range
    (or ``ROS_LOCALHOST_ONLY=1``) as SUBNET (see above); call it before the first
    ``rclpy.init``. Return the file in use."""
    path = os.environ.setdefault(PROFILES_ENV, str(PROFILES))
    if local_range() == "SUBNET":
        if os.environ.get(LOCALHOST_ONLY_ENV) == "1":
            del os.environ[LOCALHOST_ONLY_ENV]
            os.environ[RANGE_ENV] = "SUBNET"
        elif os.environ.get(RANGE_ENV) == "LOCALHOST":
            os.environ[RANGE_ENV] = "SUBNET"
    return path
