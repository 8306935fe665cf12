# baseline_node: parameters with their defaults (ros2 run radar_repr_ros baseline_node --ros-args --params-file THIS)
# keyed /**/baseline_node: it applies in any namespace (-r __ns:=/drone1)
# read once at start (read-only: restart the node to change it), except those marked (settable at run time)
/**/baseline_node:
  ros__parameters:
    # the radar config when no /radar/config is published (a driver that publishes only radar/adc): a RadarConfig .json / .yaml file or a TI mmWave SDK .cfg (xwr14xx); '' = wait for /radar/config.  Given, it wins: a /radar/config that differs is refused (config_conflict, an error logged)
    config_file: ''
    # reliable QoS with depth (no frame lost) instead of sensor-data QoS
    evaluation: false
    # range gate: ignore bins nearer than this (m; leakage, propellers)
    min_range_m: 0.3
    # refine peaks by a 3-point parabola (the paper uses bin centres)
    subbin: false
    # target window: search the reflector up to this range (m)
    target_max_range_m: 5.0
    use_sim_time: false
