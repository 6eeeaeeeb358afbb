<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS participant discovery for a simulation on one machine (dvrk_impedance's nodes,
     dvrk-run, the test suite), used when FASTRTPS_DEFAULT_PROFILES_FILE is not set already.

     Fast DDS's defaults: five initial announcements 100 ms apart, then one every 3 s. Here a
     new participant (a node, dvrk-gains, a CRTK client) that missed the others' first
     announcements was matched only at the next 3 s announcement, in about one start in three
     (wait_for_service measured 0.001-3.2 s, 12 starts). Announcing every 250 ms bounds that
     wait to a quarter of a second (0.002-0.11 s, 12 starts) for a few small packets a second
     per participant. Nothing else changes: QoS, transports and the lease (20 s) are Fast DDS's
     defaults. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="dvrk_impedance_local_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>10</count>
            <period><sec>0</sec><nanosec>20000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
