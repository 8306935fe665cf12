# recorder_node: parameters with their defaults (ros2 run radar_repr_ros recorder_node --ros-args --params-file THIS)
# keyed /**/recorder_node: it applies in any namespace (-r __ns:=/drone1)
# read once at start (read-only: restart the node to change it), except those marked (settable at run time)
/**/recorder_node:
  ros__parameters:
    # QoS of the /radar/adc subscription: reliable (default) or sensor_data (for a best-effort driver)
    adc_qos: reliable
    # the radar config when no /radar/config is published (a driver that publishes only radar/adc): a RadarConfig .json / .yaml file or a TI mmWave SDK .cfg (xwr14xx); '' = wait for /radar/config.  Given, it wins: a /radar/config that differs is refused (config_conflict, an error logged)
    config_file: ''
    # prefix of the live frame ids, e.g. 'drone1/' (stripped in the bag; frames of another frame id are dropped)
    frame_prefix: ''
    # stop and finish the bag at the first frame this many seconds (frame stamps) after the first one (0 = until Ctrl-C)
    max_duration_s: 0.0
    # stop and finish the bag after this many frames (0 = until Ctrl-C)
    max_frames: 0
    # the bag directory to write ('' = recording_<local date_time> in the current directory); it appears only once complete
    out: ''
    # replace an existing bag at out (never another directory)
    overwrite: false
    # a JSON scene stored as /scene (the scene schema; its radar_mount is the mount when /tf_static has none); '' = no scene
    scene_file: ''
    use_sim_time: false
