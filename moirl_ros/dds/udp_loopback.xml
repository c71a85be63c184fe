<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS on the loopback interface over UDP only, without the shared-memory transport.

     With ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST rmw_fastrtps uses shared memory, and there a
     torque command's publish() blocked mpc_node for 238-335 ms in 6 of 31 `moirl demo` runs
     (eProsima/Fast-DDS#6535: the shared-memory port health check waits 333 ms); with this
     profile none in 24 (the longest publish 32 ms). Use it with
     ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT (else rmw_fastrtps sets its own transports)
     and FASTRTPS_DEFAULT_PROFILES_FILE=<this file>; moirl_ros.ros_domain.use_udp_loopback
     does both. Discovery: unicast to the first 32 participants of the domain on 127.0.0.1. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>udp_loopback</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>32</maxInitialPeersRange>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="moirl_udp_loopback" is_default_profile="true">
    <rtps>
      <builtin>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
      </builtin>
      <userTransports><transport_id>udp_loopback</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
