<?xml version="1.0" encoding="UTF-8" ?>
<!-- The Fast DDS defaults of the hopper graph's processes (hopper_runtime.dds): two timings of
     Fast DDS 2.14's defaults that cost seconds on a graph that starts and stops often.
     - A participant announces itself every 0.5 s, not every 3 s. A participant that misses
       another's first announcements (one that started a moment before it) otherwise learns of
       it only at the next periodic one: the launcher's /diagnostics reader was matched about
       3 s late in six of seven 2 s runs, in none of four with this file.
     - A reliable writer sends a heartbeat every 0.1 s, not every 3 s. A reader acknowledges
       what it got when it hears one, so a writer of a low-rate topic (/diagnostics, the hop
       summaries) that waits at exit until every reader has acknowledged its last messages
       waited up to 3 s for that (measured: 2.9 s of a plant's exit).
     Everything else is Fast DDS's default, and ROS's QoS settings apply as always. A user's own
     file in FASTRTPS_DEFAULT_PROFILES_FILE takes the place of this one. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="hopper_participant" is_default_profile="true">
    <rtps>
      <builtin>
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
