# task_node: parameters with their defaults (ros2 run radar_repr_ros task_node --ros-args --params-file THIS)
# keyed /**/task_node: it applies in any namespace (-r __ns:=/drone1)
# read once at start (read-only: restart the node to change it), except those marked (settable at run time)
/**/task_node:
  ros__parameters:
    # the radar config when no /radar/config is published (a driver that publishes only radar/adc): a RadarConfig .json / .yaml file or a TI mmWave SDK .cfg (xwr14xx); '' = wait for /radar/config.  Given, it wins: a /radar/config that differs is refused (config_conflict, an error logged)
    config_file: ''
    # reliable QoS with depth (no frame lost) instead of sensor-data QoS
    evaluation: false
    # heads of which encoder: rd_ra, rd, ra, chirp or chirp_fft
    model: rd_ra
    # BLAS threads of this process (the heads run in numpy; 0 = the library's default); at most 4 per CPU this process may use
    threads: 1
    use_sim_time: false
    # heads weights file ('' = the shipped heads of the model)
    weights: ''
