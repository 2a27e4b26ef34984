<?xml version="1.0" encoding="UTF-8"?>
<!--
  The project's Fast DDS participant profile: discovery and data stay on this
  machine (as ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST does), and the shared-memory
  transport is sized for a 16x16 mesh's graph on a loaded machine.
  Use it with ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT: with LOCALHOST the
  rmw adds its own default shared-memory transport beside this one.
  scripts/env.sh and the test conftest set both; see README "Middleware".
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <!-- Fast DDS logs to stdout by default: its warnings and errors (a shared-memory
       port that another starting process was locking) went into the output of
       `photonic topic echo`. They go to stderr. -->
  <log>
    <use_default>FALSE</use_default>
    <consumer>
      <class>StdoutErrConsumer</class>
      <property><name>stderr_threshold</name><value>Log::Kind::Warning</value></property>
    </consumer>
  </log>
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>photonic_shm</transport_id>
        <type>SHM</type>
        <!-- Default 512 KB: one sample of a 16x16 graph is ~1000 messages in flight. -->
        <segment_size>4194304</segment_size>
        <!-- Default 512 messages: a lagging reader's port overflowed and the dropped
             messages waited for reliable repair (0.7 instead of ~3 samples/s). The
             recorder's port holds up to recorder_window (20) samples of a 16x16
             graph, ~8600 messages: at 8192 it still overflowed (README). -->
        <port_queue_capacity>65536</port_queue_capacity>
        <!-- Default 1 s: a listener starved for longer on 2 cores had its port
             declared dead and replaced, and its process received nothing any more. -->
        <healthy_check_timeout_ms>15000</healthy_check_timeout_ms>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>photonic_udp_localhost</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
        <!-- As the rmw's LOCALHOST range: participants discovered per host. -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <!-- A service's response writer (rmw_fastrtps looks up the profile "service"):
         it waits up to max_blocking_time (default 100 ms) for the client's response
         reader to match, then drops the response, and the client waits in vain. -->
    <publisher profile_name="service">
      <qos>
        <reliability>
          <max_blocking_time><sec>2</sec><nanosec>0</nanosec></max_blocking_time>
        </reliability>
      </qos>
    </publisher>
    <participant profile_name="photonic_localhost" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>photonic_shm</transport_id>
          <transport_id>photonic_udp_localhost</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <!-- A unicast locator, so that no multicast one is created. -->
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
