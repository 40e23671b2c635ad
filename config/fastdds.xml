<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The Fast DDS profile every pendulum_ros process loads (nodes/common.py, middleware_profile),
  unless FASTDDS_DEFAULT_PROFILES_FILE names another one. Only what differs from Fast DDS's
  defaults is here; the topics' QoS (history, depth, reliability, durability) come from the code.

  heartbeat_period: a reliable writer tells its readers which samples it holds this often, and a
  reader asks again (NACK) only after such a heartbeat. A reader that stalled (a recorder starved
  of CPU, or stopped) finds its shared-memory port full: what did not fit (here: everything past
  the 256th message of a burst) comes only by that repair. With Fast DDS's default of 3 s, a
  1 kHz writer had moved its 1000-sample history on by then, and the recorder counted the samples
  lost (msg_docs/recorder.md, "Losses"); at 0.05 s the repair comes while the history still holds
  them. The cost: 20 small heartbeats a second per writer and reader.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <data_writer profile_name="pendulum_ros_writer" is_default_profile="true">
      <times>
        <heartbeat_period>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </heartbeat_period>
      </times>
    </data_writer>
  </profiles>
</dds>
