<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS participant profile for multi-camera image traffic on one machine.
     The default shared-memory segment (512 KB) is far smaller than one 1-3 MB image, which
     made Fast DDS drop 25-80 % of best-effort images (and delay reliable ones by 100-400 ms);
     a 64 MB segment carried 4 cameras x 25 Hz at 1000x1000 without loss. UDP stays available
     for other hosts. Loaded through FASTRTPS_DEFAULT_PROFILES_FILE (tools/env.sh sets it).
     Readers: DYNAMIC history memory (each sample's payload allocated when it arrives, freed when
     it is taken). rmw_fastrtps's own choice, PREALLOCATED_WITH_REALLOC, keeps every payload of
     a reader's history grown to the largest message that reader ever received: raw images of
     varied sizes left the node ~250 MB larger after the input returned to normal (bench_memory:
     RSS after / after warm-up 1.38; 1.10 with DYNAMIC, at the same rate). rmw_fastrtps applies
     these endpoint settings only with RMW_FASTRTPS_USE_QOS_FROM_XML=1 (tools/env.sh sets it); the
     QoS the code asks for (reliability, depth, durability) still applies. Writers keep rmw's
     choice, stated here since the variable hands that choice to this file. -->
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
  <data_reader profile_name="readers" is_default_profile="true">
    <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
  </data_reader>
  <data_writer profile_name="writers" is_default_profile="true">
    <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
  </data_writer>
</profiles>
