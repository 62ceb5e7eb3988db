<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS participant profile for multi-camera image traffic on one machine.
     The default shared-memory segment (512 KB) is far smaller than one 1-3 MB image, which
     made Fast DDS drop 25-80 % of best-effort images (and delay reliable ones by 100-400 ms);
     a 64 MB segment carried 4 cameras x 25 Hz at 1000x1000 without loss. UDP stays available
     for other hosts. Loaded through FASTRTPS_DEFAULT_PROFILES_FILE (tools/env.sh sets it). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_big</transport_id>
      <type>SHM</type>
      <segment_size>67108864</segment_size>
      <port_queue_capacity>1024</port_queue_capacity>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="big_shm" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_big</transport_id>
        <transport_id>udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
