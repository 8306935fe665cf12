# evaluator_node: parameters with their defaults (ros2 run radar_repr_ros evaluator_node --ros-args --params-file THIS)
# keyed /**/evaluator_node: it applies in any namespace (-r __ns:=/drone1)
# read once at start (read-only: restart the node to change it), except those marked (settable at run time)
/**/evaluator_node:
  ros__parameters:
    # also evaluate the classical row 'radar' on /radar/baseline/...
    baseline: true
    # reliable QoS with depth (no frame lost) instead of sensor-data QoS
    evaluation: false
    # stop the node once the report is written
    exit_on_done: false
    # count every publisher beyond the graph's own on the run's topics as foreign_publishers (the run is then not complete)
    exclusive_topics: false
    # Table II row of the estimates on /radar/... ('' = none); it must be the row of task_node's model (a different one is counted as row_mismatch)
    learned: RD+RAVAE
    # write the report here at the end of the replay or on SIGINT ('' = none)
    report_dir: ''
    use_sim_time: false
