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
  transports: the same two Fast DDS uses by default (shared memory on this host, UDPv4 beyond
  it), declared here so the shared-memory one can be given healthy_check_timeout_ms = 15 s. A
  reader frozen for 3 s (a recorder stopped or starved) with Fast DDS's built-in transports
  stopped receiving for good in 2 of 15 trials (a 1 kHz writer on 8 topics; after SIGCONT the
  reader took nothing more, and counted no loss, for it saw no gap); with these, 0 of 20.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>pendulum_ros_shm</transport_id>
        <type>SHM</type>
        <healthy_check_timeout_ms>15000</healthy_check_timeout_ms>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>pendulum_ros_udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="pendulum_ros_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>pendulum_ros_shm</transport_id>
          <transport_id>pendulum_ros_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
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
