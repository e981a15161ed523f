<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile for the camera streams and Observations (480x640 RGB-D frames are ~1-2 MB).

  Fast DDS's default shared-memory segment is 512 KB, so larger messages fall back to fragmented UDP:
  about 10 ms p50 / 250 ms p99 at 480x640, and lost fragments with best-effort QoS. A 32 MB segment
  carries them in shared memory. UDPv4 stays for discovery and for peers on other machines.
  Loaded with FASTRTPS_DEFAULT_PROFILES_FILE; `ssm-vla launch` / `demo` set it for their nodes
  unless it is already set (docs/OBSERVATIONS.md). In Docker, give the container a /dev/shm larger
  than the default 64 MB (docker run: the shm-size option, e.g. 1g): every participant maps its own segment.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>ssm_vla_shm</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
      <maxMessageSize>16777216</maxMessageSize>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>ssm_vla_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="ssm_vla_large_messages" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>ssm_vla_shm</transport_id>
        <transport_id>ssm_vla_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
