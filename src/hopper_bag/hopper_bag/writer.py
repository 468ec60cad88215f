"""Write rosbag2 (Jazzy) bag directories: ``metadata.yaml`` version 9 beside ``<dir>_0.mcap``.

The MCAP file has the ``ros2`` profile, ``ros2msg`` schemas with the full definitions, ``cdr``
channels carrying ``offered_qos_profiles`` and ``topic_type_hash``, chunks, a summary with
statistics, and rosbag2's own ``rosbag2`` metadata record, as rosbag2's MCAP storage writes them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.writer import CompressionType, Writer

from hopper_bag.msgdef import message_definition, type_hash

CHUNK_BYTES = 256 * 1024  # at the graph's rate a chunk closes about every 0.5 s


def qos_dict(reliability: str = "reliable", durability: str = "volatile", depth: int = 10
             ) -> dict:
    """One offered QoS profile in metadata version 9 form."""
    never = {"sec": 9223372036, "nsec": 854775807}
    return {"history": "keep_last", "depth": depth, "reliability": reliability,
            "durability": durability, "deadline": dict(never), "lifespan": dict(never),
            "liveliness": "automatic", "liveliness_lease_duration": dict(never),
            "avoid_ros_namespace_conventions": False}


@dataclass
class _Topic:
    name: str
    type: str
    qos: list[dict]
    channel_id: int
    count: int = 0


@dataclass
class BagWriter:
    """Write serialized (CDR) messages of several topics into a rosbag2 directory."""

    directory: Path
    chunk_bytes: int = CHUNK_BYTES
    topics: dict[str, _Topic] = field(default_factory=dict)
    custom_data: dict[str, str] = field(default_factory=dict)  # rosbag2's, written at close

    def __post_init__(self) -> None:
        self.directory = Path(self.directory)
        if self.directory.exists() and any(self.directory.iterdir()):
            raise FileExistsError(f"bag directory {self.directory} exists and is not empty")
        self.directory.mkdir(parents=True, exist_ok=True)
        self.file_name = f"{self.directory.name}_0.mcap"
        self._fh = open(self.directory / self.file_name, "wb")
        self._writer = Writer(self._fh, chunk_size=self.chunk_bytes,
                              compression=CompressionType.NONE)
        self._writer.start(profile="ros2", library="hopper_bag (rosbag2 mcap layout)")
        self._schemas: dict[str, int] = {}
        self.t_min: int | None = None
        self.t_max = 0
        self._last_flush = time.monotonic()
        self.closed = False

    def add_topic(self, name: str, type_name: str, qos: list[dict] | None = None) -> None:
        if name in self.topics:
            return
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding="ros2msg",
                data=message_definition(type_name).encode())
        qos = qos or [qos_dict()]
        cid = self._writer.register_channel(
            topic=name, message_encoding="cdr", schema_id=self._schemas[type_name],
            metadata={"offered_qos_profiles": yaml.safe_dump(qos, sort_keys=False),
                      "topic_type_hash": type_hash(type_name)})
        self.topics[name] = _Topic(name, type_name, qos, cid)

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        t = self.topics[topic]
        self._writer.add_message(channel_id=t.channel_id, log_time=log_time_ns, data=data,
                                 publish_time=publish_time_ns or log_time_ns, sequence=t.count)
        t.count += 1
        self.t_min = log_time_ns if self.t_min is None else min(self.t_min, log_time_ns)
        self.t_max = max(self.t_max, log_time_ns)
        now = time.monotonic()
        if now - self._last_flush > 0.5:  # finished chunks reach the disk: a SIGKILL loses <1 s
            self._fh.flush()
            self._last_flush = now

    def metadata(self) -> dict:
        start = self.t_min or 0
        duration = max(0, self.t_max - start)
        count = sum(t.count for t in self.topics.values())
        return {"rosbag2_bagfile_information": {
            "version": 9,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": t.name, "type": t.type,
                                    "serialization_format": "cdr",
                                    "offered_qos_profiles": t.qos,
                                    "type_description_hash": type_hash(t.type)},
                 "message_count": t.count}
                for t in self.topics.values()],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [{"path": self.file_name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": count}],
            "custom_data": dict(self.custom_data),
            "ros_distro": "jazzy",
        }}

    def close(self) -> None:
        """Finish the MCAP (summary, statistics, rosbag2 record) and write metadata.yaml."""
        if self.closed:
            return
        meta = self.metadata()
        self._writer.add_metadata("rosbag2", {"serialized_metadata": yaml.safe_dump(
            meta["rosbag2_bagfile_information"], sort_keys=False)})
        self._writer.finish()
        self._fh.close()
        (self.directory / "metadata.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
        self.closed = True
