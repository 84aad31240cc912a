<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS (2.14, rmw_fastrtps_cpp on Jazzy) participant profile for hydroarm: DDS on loopback
  only, and discovery that does not stall for 3 s. See docs/DEVELOPING.md, "DDS on loopback".

  Applied with FASTRTPS_DEFAULT_PROFILES_FILE=<this file> (the Fast DDS 2.x name; 3.x reads
  FASTDDS_DEFAULT_PROFILES_FILE, set too) and ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT:
  with LOCALHOST, rmw_fastrtps (participant.cpp) adds its own shared-memory and UDPv4 transports
  on top of this profile's, and its UDPv4 transport has no interface whitelist (it binds 0.0.0.0
  and a socket on every other interface's address). SYSTEM_DEFAULT leaves the transports and
  locators to this profile. hydroarm_control.experiments.loopback sets both variables (tests,
  experiments, benchmarks); it falls back to LOCALHOST if this file is missing or malformed,
  never to Fast DDS's defaults (multicast on every interface).

  Transports: shared memory (this host only) and UDPv4 whitelisted to 127.0.0.1, every socket
  bound to 127.0.0.1. Discovery: unicast to 127.0.0.1 only (initial peers, participant ports
  0..31 of the domain as rmw_fastrtps's LOCALHOST mode), no multicast locator.

  Discovery timing. A participant's first announcement goes out before its receivers are
  registered (Fast DDS RTPSParticipantImpl::enable: BuiltinProtocols::enable announces, then
  RegisterReceiver), so the reply of a participant that already runs (it answers a new
  participant at once) can be lost; the new participant then learns of the older one only at
  the older one's next announcement: 3 s later with the defaults (initialAnnouncements 5 x 0.1 s,
  leaseAnnouncement 3 s). `python -m bench discovery` measured it (3 subscribers, then their
  publisher, 0.2 s apart): median 0.009 s but p90 1.85 s, 9 of 36 over 1 s; only announcements
  of the older participants cured it (more announcements by the publisher alone did not). So:
  - initialAnnouncements 20 x 0.1 s: a participant keeps announcing fast for its first 2 s,
    so processes started together (a test, an experiment run) find each other within ~0.1 s;
  - leaseAnnouncement 0.5 s: a participant that joins later is found within ~0.5 s.
  Both chosen on that benchmark (figures in docs/DEVELOPING.md). leaseDuration stays 20 s.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>hydroarm_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>hydroarm_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>

    <!-- Reliable writers' heartbeat 50 ms instead of 3 s, as in config/fastdds.xml (the profile
         run_node applies when none is set): a restarted node's first samples, dropped while its
         reader had not matched the writer, held every later one back until the next heartbeat,
         and the lock-step chain stalled 3.0-3.7 s after a restart (docs/lockstep.md, "When a
         node (re)starts"). -->
    <data_writer profile_name="hydroarm_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>

    <participant profile_name="hydroarm_loopback" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>hydroarm_shm</transport_id>
          <transport_id>hydroarm_udp_loopback</transport_id>
        </userTransports>
        <builtin>
          <discovery_config>
            <leaseDuration>
              <sec>20</sec>
            </leaseDuration>
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>500000000</nanosec>
            </leaseAnnouncement>
            <initialAnnouncements>
              <count>20</count>
              <period>
                <sec>0</sec>
                <nanosec>100000000</nanosec>
              </period>
            </initialAnnouncements>
          </discovery_config>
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
      </rtps>
    </participant>
  </profiles>
</dds>
