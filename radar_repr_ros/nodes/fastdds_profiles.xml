<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of the radar_repr_ros nodes: a 16 MiB shared-memory segment (the default 512 KiB
     is smaller than one 1 MiB ADC frame, so frames between processes fell back to fragmented UDP:
     4.4 frames/s lossless replay instead of 47, radar-repr bench graph).  The nodes use it unless
     FASTRTPS_DEFAULT_PROFILES_FILE is already set or another RMW is selected. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_big</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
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
