<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of the radar_repr_ros nodes: a 4 MiB shared-memory segment per participant.
     The default 512 KiB is smaller than one 1 MiB ADC frame (16 fragments of 64 KiB in flight), so
     frames between processes fell back to fragmented UDP: 4.4 frames/s lossless replay instead of
     47 (radar-repr bench graph).  4 MiB holds four frames in flight.  Each participant writes its
     whole segment when it creates it, so the segment is resident in every node process: 16 MiB
     cost 18 MB of RSS per node (110 MB for the six), 4 MiB costs 6 MB (scripts/graph_resources.py).
     The nodes use it unless FASTRTPS_DEFAULT_PROFILES_FILE is already set or another RMW is
     selected. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_big</transport_id>
      <type>SHM</type>
      <segment_size>4194304</segment_size>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="radar_repr_ros" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_big</transport_id>
      </userTransports>
      <useBuiltinTransports>true</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
