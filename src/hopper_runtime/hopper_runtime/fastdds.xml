<?xml version="1.0" encoding="UTF-8" ?>
<!-- The Fast DDS defaults of the hopper graph's processes (hopper_runtime.dds).
     - Transport: UDP on the loopback interface only, without Fast DDS's shared-memory
       transport. A participant opens another's shared-memory port when it first sends to it,
       and Fast DDS 2.14 then checks that port's listeners: a listener that its process's
       watchdog has just verified answers only when its wait of a third of
       healthy_check_timeout_ms (333 ms by default) times out, and the check sleeps that long
       while holding the participant's send lock, so every writer of the process waits with
       it. On the hardware chain that was a driver held 0.3 s inside the publish of a sample,
       the board's 100 ms watchdog expiring and the driver disarming, in about one run in five
       (10 of 49 runs had such a stall, 0 of 12 over UDP). ROS's LOCALHOST discovery range
       adds that transport back, so under this file the graph's processes use SUBNET instead
       (hopper_runtime.dds.use_profile), which the loopback-only transport confines to this
       host as LOCALHOST did: its participants find each other through the loopback ports of
       participants 0-31, and a tool of your own (any range, any profile) finds them there.
     - A participant announces itself every 0.5 s, not every 3 s. A participant that misses
       another's first announcements (one that started a moment before it) otherwise learns of
       it only at the next periodic one: the launcher's /diagnostics reader was matched about
       3 s late in six of seven 2 s runs, in none of four with this file.
     - A reliable writer sends a heartbeat every 0.1 s, not every 3 s. A reader acknowledges
       what it got when it hears one, so a writer of a low-rate topic (/diagnostics, the hop
       summaries) that waits at exit until every reader has acknowledged its last messages
       waited up to 3 s for that (measured: 2.9 s of a plant's exit).
     Everything else is Fast DDS's default, and ROS's QoS settings apply as always. A user's own
     file in FASTRTPS_DEFAULT_PROFILES_FILE takes the place of this one (and the graph then
     uses ROS's LOCALHOST range, with its shared-memory transport). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>hopper_loopback_udp</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="hopper_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>hopper_loopback_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <initialPeersList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </initialPeersList>
        <discovery_config>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>500000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="hopper_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
