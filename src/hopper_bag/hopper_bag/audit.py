"""Whether a recorded hardware run's bag holds every torque write (no ROS; reads the MCAP).

The recorder's own account (:mod:`hopper_bag.losses`) counts what a writer's sequence numbers
skipped; it cannot count what was still on its way when it stopped. The hardware driver counts
its torque writes (``torques_written`` in its 1 Hz ``/diagnostics`` report), and every write
before a report is published before that report, but for those whose echo it still awaits
(CAN, ``torques_awaiting_echo``): so a bag that holds a report holds, or has in its account,
at least as many writes as that report counted, less those."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

WRITES = "/hopper/applied_torque"
DRIVER_STATUS = "hopper/driver"


@dataclass(frozen=True)
class WritesAudit:
    counted: int   # the driver's count in its last report in the bag
    recorded: int  # torque writes in the bag
    lost: int      # in the recorder's account of lost messages

    @property
    def missing(self) -> int:
        """Writes the driver counted that are neither in the bag nor in its account."""
        return max(0, self.counted - self.recorded - self.lost)


def audit_writes(bag: Path) -> WritesAudit | None:
    """The torque writes of a hardware driver's bag against its own count (None: the bag holds
    no report of a driver)."""
    from mcap_ros2.reader import read_ros2_messages

    from hopper_bag.losses import in_bag
    from hopper_bag.repair import find_mcap

    path = find_mcap(Path(bag))
    counted, recorded = None, 0
    for m in read_ros2_messages(str(path), topics=["/diagnostics", WRITES]):
        if m.channel.topic == WRITES:
            recorded += 1
            continue
        for st in m.ros_msg.status:
            if st.name == DRIVER_STATUS:
                values = {kv.key: kv.value for kv in st.values}
                if "torques_written" in values:
                    counted = (int(values["torques_written"])
                               - int(values.get("torques_awaiting_echo", "0")))
    if counted is None:
        return None
    account = in_bag(path)
    return WritesAudit(counted, recorded, account[WRITES].lost if WRITES in account else 0)
