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

  fastdds.type_propagation disabled: no XTypes type information is sent or taken in discovery,
  and the TypeLookup service is off; endpoints match by topic and type name, as ROS 2 types need.
  With it on (Fast DDS 3's default) a recorder process crashed with SIGSEGV in Fast DDS's
  TypeLookup reply thread (TypeLookupManager::notify_callbacks, gdb on its core file), after the
  graph had waited 20 s for its endpoints, Fast DDS's default TypeLookup request timeout: 3 of 45
  recorded runs here, and the same 20 s wait and crash failed a test of a fresh-clone suite run.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <participant profile_name="pendulum_ros_participant" is_default_profile="true">
      <rtps>
        <propertiesPolicy>
          <properties>
            <property>
              <name>fastdds.type_propagation</name>
              <value>disabled</value>
            </property>
          </properties>
        </propertiesPolicy>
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
