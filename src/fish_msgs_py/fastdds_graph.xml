<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile of the fish graph (fish_msgs_py.dds; docs/architecture.md,
  "Discovery"). One change from Fast DDS's defaults: a participant re-announces itself every
  0.25 s instead of every 3 s.

  Why: fish-run creates its recorder's participant while the five node processes are still
  importing; its five initial announcements (Fast DDS default: 5 at 0.1 s) are over before any
  node's participant exists, and a node learns of the recorder only at its next periodic
  announcement, 3 s later. Measured on the 2-core machine (30 s lockstep run, 3 interleaved
  runs each): launch to first state 3.89-3.97 s with the defaults, 2.06-2.36 s with this
  profile; the loop was not slower (5.99-6.56 s against 6.93-8.03 s). The traffic it adds is
  one small DATA(p) per participant every 0.25 s.

  A profile file the user names in FASTRTPS_DEFAULT_PROFILES_FILE or
  FASTDDS_DEFAULT_PROFILES_FILE wins: this one is then not used.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="fish_graph" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>250000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
