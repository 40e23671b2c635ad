<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The Fast DDS profile of a composed graph with transport:=intra (nodes/common.py,
  middleware_profile): config/fastdds.xml's writer profile, and a participant that does not
  match its own endpoints (fastdds.ignore_local_endpoints). The nodes of that process hand each
  other their messages over the in-process bus (nodes/intra.py); DDS carries only what readers
  in other processes take, and nothing published in the process comes back to it as a copy.
  Type propagation is off as in config/fastdds.xml (why: there).
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <participant profile_name="pendulum_ros_intra_participant" is_default_profile="true">
      <rtps>
        <propertiesPolicy>
          <properties>
            <property>
              <name>fastdds.ignore_local_endpoints</name>
              <value>true</value>
            </property>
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
