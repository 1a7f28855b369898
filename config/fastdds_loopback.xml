<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile that keeps every socket of a phrii node on loopback (docs/network.md).
     Use it with ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT, so that rmw_fastrtps leaves
     the transports to this file (with LOCALHOST the rmw adds a UDPv4 transport of its own,
     with no interface whitelist, whose two send sockets bind 0.0.0.0 and the LAN address):
       export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
       export FASTRTPS_DEFAULT_PROFILES_FILE=$PWD/config/fastdds_loopback.xml  # Fast DDS 2.x
       export FASTDDS_BUILTIN_TRANSPORTS=SHM  # if this file fails to load: no UDP, not the LAN
     Discovery is then unicast to 127.0.0.1 only (no multicast group is joined), so it
     meets the LOCALHOST nodes of the same domain on this machine and nothing else. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>phrii_udp_loopback</transport_id>
        <type>UDPv4</type>
        <!-- as many participants on this machine as rmw_fastrtps's LOCALHOST mode -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>phrii_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="phrii_loopback" is_default_profile="true">
      <rtps>
        <builtin>
          <!-- a unicast metatraffic locator and no multicast one: Fast DDS then creates
               no default multicast listener (239.255.0.1), so no group is joined -->
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
        </builtin>
        <userTransports>
          <transport_id>phrii_shm</transport_id>
          <transport_id>phrii_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
