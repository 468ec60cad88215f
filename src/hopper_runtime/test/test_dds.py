"""The nodes' DDS profile: a node's main points Fast DDS at the package's profile before the
process's first participant, unless the user names a file of their own, and Fast DDS reads the
file without an error (it would say one on the node's output, as it does for a broken copy)."""

import os
import subprocess
import sys
import textwrap

from hopper_runtime import dds

# a node that says which profile file its process had once its participant was up, and ends
PROBE = textwrap.dedent("""
    import os
    from rclpy.node import Node
    import hopper_runtime.node as rn

    class Probe(Node):
        def __init__(self):
            super().__init__("profile_probe")
            print("profile:", os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE"), flush=True)
            raise SystemExit(0)

    rn.spin(Probe)
""")


def _probe(**env: str) -> str:
    base = {k: v for k, v in os.environ.items() if k != dds.PROFILES_ENV}
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                         timeout=60, env={**base, "ROS_DOMAIN_ID": "232",
                                          "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", **env})
    assert out.returncode == 0, out.stdout + out.stderr
    return out.stdout + out.stderr


def test_a_node_reads_the_packages_profile_and_fast_dds_takes_it_without_an_error():
    out = _probe()
    assert f"profile: {dds.PROFILES}" in out, out
    assert "XMLPARSER" not in out, out


def test_a_users_own_profile_file_is_kept(tmp_path):
    mine = tmp_path / "mine.xml"
    mine.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n<profiles xmlns='
                    '"http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"/>\n')
    out = _probe(**{dds.PROFILES_ENV: str(mine)})
    assert f"profile: {mine}" in out and "XMLPARSER" not in out, out


def test_a_broken_profile_is_said_on_the_nodes_output(tmp_path):
    # the check above can fail: Fast DDS says what it could not parse
    broken = tmp_path / "broken.xml"
    broken.write_text(dds.PROFILES.read_text().replace("leaseAnnouncement", "leaseAnouncement"))
    assert "XMLPARSER" in _probe(**{dds.PROFILES_ENV: str(broken)})
