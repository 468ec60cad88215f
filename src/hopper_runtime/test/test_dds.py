"""The nodes' DDS profile: a node's main points Fast DDS at the package's profile before the
process's first participant, unless the user names a file of their own, and Fast DDS reads the
file without an error (it would say one on the node's output, as it does for a broken copy).
Under it a node has no shared-memory transport, even when asked for the LOCALHOST range (or
ROS_LOCALHOST_ONLY), and a tool of the user's on this host (Fast DDS's defaults, LOCALHOST)
still hears it."""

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
            print("range:", os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE"), flush=True)
            print("localhost_only:", os.environ.get("ROS_LOCALHOST_ONLY"), flush=True)
            names = set()  # the process's threads: Fast DDS names each transport's receivers
            for tid in os.listdir("/proc/self/task"):
                try:
                    names.add(open(f"/proc/self/task/{tid}/comm").read().strip())
                except OSError:
                    pass
            print("threads:", " ".join(sorted(names)), flush=True)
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


def test_under_the_profile_a_node_asked_for_localhost_has_no_shared_memory_transport():
    # Fast DDS's shared-memory port check can hold every send of a participant for 0.33 s
    # (fastdds.xml); ROS's LOCALHOST range would add that transport back
    out = _probe()  # with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
    assert "range: SUBNET" in out, out
    assert "dds.udp" in out and "dds.shm" not in out, out


def test_under_the_profile_the_deprecated_localhost_only_brings_no_shared_memory_back():
    # rcl turns ROS_LOCALHOST_ONLY=1 into the LOCALHOST range over whatever the range says
    out = _probe(ROS_LOCALHOST_ONLY="1", ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET")
    assert "range: SUBNET" in out and "localhost_only: None" in out, out
    assert "dds.udp" in out and "dds.shm" not in out, out


def test_a_users_own_profile_file_is_kept(tmp_path):
    mine = tmp_path / "mine.xml"
    mine.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n<profiles xmlns='
                    '"http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"/>\n')
    out = _probe(**{dds.PROFILES_ENV: str(mine)})
    assert f"profile: {mine}" in out and "XMLPARSER" not in out, out
    # and with it the range asked for, and ROS's transports for it (shared memory among them)
    assert "range: LOCALHOST" in out and "dds.shm" in out, out


# a node under the package's profile that says "hello" until its reader has come and gone, and
# a plain rclpy listener with Fast DDS's defaults and the LOCALHOST range (as a user's tool)
TALKER = textwrap.dedent("""
    import time
    from rclpy.node import Node
    from std_msgs.msg import String
    import hopper_runtime.node as rn

    class Talker(Node):
        def __init__(self):
            super().__init__("profile_talker")
            self.pub = self.create_publisher(String, "/profile_probe", 10)
            self.matched = False
            self.create_timer(0.05, self.tick)
            self.end = time.monotonic() + 30.0

        def tick(self):
            readers = self.pub.get_subscription_count()
            self.pub.publish(String(data="hello"))
            if (self.matched and not readers) or time.monotonic() > self.end:
                raise SystemExit(0)
            self.matched |= readers > 0

    rn.spin(Talker)
""")
LISTENER = textwrap.dedent("""
    import rclpy
    from std_msgs.msg import String

    rclpy.init()
    node = rclpy.create_node("users_listener")
    got = []
    node.create_subscription(String, "/profile_probe", lambda m: got.append(m.data), 10)
    end = node.get_clock().now().nanoseconds + 30_000_000_000
    while not got and node.get_clock().now().nanoseconds < end:
        rclpy.spin_once(node, timeout_sec=0.1)
    print("heard:", got[:1], flush=True)
""")


def test_a_users_tool_with_fast_dds_defaults_hears_a_node_under_the_profile():
    # domain 98: below the graph tests' 100-229 and the fixed ones of the runtime's tests
    base = {k: v for k, v in os.environ.items() if k != dds.PROFILES_ENV}
    env = {**base, "ROS_DOMAIN_ID": "98", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    listener = subprocess.Popen([sys.executable, "-c", LISTENER], env=env, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    talker = subprocess.run([sys.executable, "-c", TALKER], env=env, capture_output=True,
                            text=True, timeout=60)
    out, _ = listener.communicate(timeout=60)
    assert talker.returncode == 0, talker.stdout + talker.stderr
    assert "heard: ['hello']" in out, out + talker.stdout + talker.stderr


def test_a_broken_profile_is_said_on_the_nodes_output(tmp_path):
    # the check above can fail: Fast DDS says what it could not parse
    broken = tmp_path / "broken.xml"
    broken.write_text(dds.PROFILES.read_text().replace("leaseAnnouncement", "leaseAnouncement"))
    assert "XMLPARSER" in _probe(**{dds.PROFILES_ENV: str(broken)})
