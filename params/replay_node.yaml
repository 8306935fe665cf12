# replay_node: parameters with their defaults (ros2 run radar_repr_ros replay_node --ros-args --params-file THIS)
# keyed /**/replay_node: it applies in any namespace (-r __ns:=/drone1)
# read once at start (read-only: restart the node to change it), except those marked (settable at run time)
/**/replay_node:
  ros__parameters:
    # bag directories (or .mcap files) to play, in order
    bags: ['']
    # at a rate: what falls due within this many ms goes out in one wake-up (at most this early, never late); fewer wake-ups, less CPU
    batch_ms: 50.0
    # lossless replay: reliable QoS, waits for subscribers and the evaluator
    evaluation: false
    # prefix of the recorded frame ids (radar_link, base_link), e.g. 'drone1/' for a second drone; the world frame mocap stays shared
    frame_prefix: ''
    # start again after the last bag (ignored in evaluation mode)
    loop: false
    # evaluation mode: frames the evaluator may lag behind
    max_lag_frames: 20
    # evaluation mode: matched /radar/config subscriptions to wait for (0: as many as the graph shows)
    min_config_subscribers: 0
    # evaluation mode: matched /radar/adc subscriptions to wait for
    min_subscribers: 1
    # playback speed: 1.0 = recorded 5 Hz; 0 = as fast as allowed (settable at run time)
    rate: 1.0
    use_sim_time: false
    # evaluation mode: also wait for the evaluator (pose subscription, progress)
    wait_for_evaluator: true
    # evaluation mode: give up waiting for subscribers/evaluator after this
    wait_timeout_s: 60.0
