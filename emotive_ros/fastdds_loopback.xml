<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile: every participant binds and sends on 127.0.0.1 only (UDPv4, no shared
     memory, no multicast). Loaded by the tests, `make demo` and the benches through
     FASTDDS_DEFAULT_PROFILES_FILE (emotive_ros/dds.py); a node started by hand does not
     load it and keeps ROS's normal discovery. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>emotive_udp_loopback</transport_id>
        <type>UDPv4</type>
        <!-- initial peers without a port reach participant ids 0..N-1 on 127.0.0.1; the default 4
             leaves two participants with ids >= 4 (a test process, a node, a player...) blind -->
        <maxInitialPeersRange>64</maxInitialPeersRange>
        <!-- 4 MB socket buffers (Linux caps them at net.core.rmem_max / wmem_max): a node's 1 ms event
             packets from another process arrive as bursts of datagrams; the 208 kB default dropped
             hundreds per second while the receiving process was busy (bench/node.py) -->
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="emotive_loopback" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>emotive_udp_loopback</transport_id>
        </userTransports>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
        <defaultUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </defaultUnicastLocatorList>
      </rtps>
    </participant>
  </profiles>
</dds>
