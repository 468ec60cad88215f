"""``hopper_bag.repair`` on bags cut as a killed recorder leaves them: what the finished chunks
hold comes back, the damaged original is kept (a second one beside the first, never over it),
and a complete bag is left as it is."""

import struct

from hopper_bag.repair import repair
from hopper_bag.writer import BagWriter

N = 3000  # messages, in chunks of 4 KiB


def _bag(path):
    w = BagWriter(path, chunk_bytes=4096)
    w.add_topic("/x", "std_msgs/msg/Float64")
    for k in range(N):
        w.write("/x", b"\x00\x01\x00\x00" + b"\x00" * 4 + struct.pack("<d", k), k * 1_000_000,
                k * 1_000_000)
    w.close()
    return path / f"{path.name}_0.mcap"


def _cut(mcap, keep: float) -> None:
    data = mcap.read_bytes()
    mcap.write_bytes(data[:int(len(data) * keep)])
    (mcap.parent / "metadata.yaml").unlink(missing_ok=True)


def test_a_complete_bag_is_left_as_it_is(tmp_path):
    mcap = _bag(tmp_path / "run")
    before = {f.name: f.read_bytes() for f in mcap.parent.iterdir()}
    assert repair(mcap.parent) is None
    assert repair(mcap) is None  # named by its file
    assert {f.name: f.read_bytes() for f in mcap.parent.iterdir()} == before


def test_a_cut_bag_comes_back_and_each_damaged_original_is_kept(tmp_path):
    mcap = _bag(tmp_path / "run")
    _cut(mcap, 0.8)
    first_cut = mcap.read_bytes()
    counts = repair(mcap.parent)
    assert counts is not None and 0.5 * N < counts["/x"] < N  # the summary's bytes went first
    first = counts["/x"]
    assert (mcap.parent / "metadata.yaml").is_file()
    assert (mcap.parent / "run_0.mcap.damaged").read_bytes() == first_cut
    assert repair(mcap.parent) is None  # repaired: complete
    # damaged again (another cut recording put in its place)
    other = _bag(tmp_path / "other" / "run")
    _cut(other, 0.5)
    mcap.write_bytes(other.read_bytes())
    (mcap.parent / "metadata.yaml").unlink()
    counts = repair(mcap.parent)
    assert counts is not None and 0.3 * N < counts["/x"] < first
    assert (mcap.parent / "run_0.mcap.damaged").read_bytes() == first_cut
    assert (mcap.parent / "run_0.mcap.damaged.1").exists()
