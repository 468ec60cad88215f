"""Recover a bag whose recorder died (SIGKILL, power loss): everything in the finished chunks.

The MCAP file of a killed recorder has no summary and no footer, and may end inside a chunk.
This reads it record by record (with CRC checks) up to the first damaged or missing byte, and
writes a complete bag again: MCAP with summary and ``metadata.yaml``. The damaged original is
kept beside it as ``<name>.damaged`` (``.damaged.1`` and on where that is taken). A bag that
reads to its footer without damage and has its ``metadata.yaml`` is complete: it is left as it
is.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import yaml
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader

from hopper_bag.writer import BagWriter


class BagError(ValueError):
    """The directory is not a bag this tool can read."""


def find_mcap(bag: Path) -> Path:
    bag = Path(bag)
    if bag.is_file() and bag.suffix == ".mcap":
        return bag
    if not bag.exists():
        raise BagError(f"{bag}: no such bag (neither a directory nor an .mcap file)")
    files = sorted(bag.glob("*.mcap"))
    if not files:
        raise BagError(f"{bag}: no .mcap file in it")
    return files[0]


def read_recoverable(path: Path) -> tuple[dict[int, Schema], dict[int, Channel], list[Message],
                                          str | None]:
    """Schemas, channels and messages up to the first damage; the reason reading stopped (None
    where the file read to its footer)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    stopped: str | None = "no footer: the file ends early"
    with open(path, "rb") as fh:
        try:
            for record in StreamReader(fh, validate_crcs=True).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    messages.append(record)
                elif isinstance(record, Footer):
                    stopped = None
        except (McapError, EOFError, ValueError, OSError) as exc:  # truncated or corrupt tail
            stopped = f"{type(exc).__name__}: {exc}"
    return schemas, channels, messages, stopped


def repair(bag: str | Path) -> dict[str, int] | None:
    """Rewrite ``bag`` from what its MCAP still holds; returns the message count per topic, or
    None where the bag is complete (left as it is)."""
    src = find_mcap(Path(bag))
    bag = src.parent  # the bag's directory, also where its .mcap file was named
    schemas, channels, messages, stopped = read_recoverable(src)
    if stopped is None and (bag / "metadata.yaml").is_file():
        return None
    if not channels:
        raise BagError(f"{src}: no channel could be read ({stopped})")
    tmp = Path(tempfile.mkdtemp(prefix="hopper-repair-")) / bag.name
    out = BagWriter(tmp)
    for ch in channels.values():
        qos = yaml.safe_load(ch.metadata.get("offered_qos_profiles", "")) or None
        out.add_topic(ch.topic, schemas[ch.schema_id].name, qos)
    for m in messages:
        out.write(channels[m.channel_id].topic, m.data, m.log_time, m.publish_time)
    out.close()
    kept = src.with_name(src.name + ".damaged")
    n = 0
    while kept.exists():  # an earlier repair's original is kept too
        n += 1
        kept = src.with_name(f"{src.name}.damaged.{n}")
    src.rename(kept)
    (bag / "metadata.yaml").unlink(missing_ok=True)
    for f in tmp.iterdir():
        shutil.move(str(f), bag / f.name)
    return {t.name: t.count for t in out.topics.values()}
