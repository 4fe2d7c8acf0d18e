<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for graph_opt with large pose graphs (thousands of vertices: messages of
  megabytes). Load it in BOTH the SLAM node's and utility_server's environment:

    export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix graph_opt)/share/graph_opt/config/fastdds_large_graphs.xml

  (this Fast DDS, 2.14, reads FASTRTPS_DEFAULT_PROFILES_FILE, not FASTDDS_DEFAULT_PROFILES_FILE).
  Without it, a large message that loses a fragment is repaired only after the writer's next
  heartbeat, by default 3 s later. With a heartbeat every 0.1 s the repair comes within 0.1 s.
  It also gives each participant a shared-memory transport of 32 MB segments (Fast DDS's
  default is 512 KB): a graph message of megabytes then goes between processes on one host in
  one piece instead of as UDP fragments; UDP stays for everything else (discovery, other
  hosts), and participants without the profile still talk to these over either.
  The ROS QoS (reliability, durability, history, depth) still comes from the code: this profile
  changes only the transports and the reliable writers' timing. docs/latency.md gives the
  measurements.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>graph_opt_shm</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
      <maxMessageSize>33554432</maxMessageSize>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>graph_opt_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="graph_opt_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>graph_opt_shm</transport_id>
        <transport_id>graph_opt_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
  <data_writer profile_name="graph_opt_default_writer" is_default_profile="true">
    <qos>
      <reliability>
        <kind>RELIABLE</kind>
      </reliability>
    </qos>
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeatPeriod>
      <nackResponseDelay>
        <sec>0</sec>
        <nanosec>0</nanosec>
      </nackResponseDelay>
    </times>
  </data_writer>
</profiles>
