# viz_node: parameters with their defaults (ros2 run radar_repr_ros viz_node --ros-args --params-file THIS)
# keyed /**/viz_node: it applies in any namespace (-r __ns:=/drone1)
# read once at start (read-only: restart the node to change it), except those marked (settable at run time)
/**/viz_node:
  ros__parameters:
    # allow a host beyond loopback: anyone who reaches the port sees every stream
    allow_remote: false
    # web pages (Origin) allowed to connect besides loopback and host, e.g. the Foxglove web app; any other Origin is refused (HTTP 403)
    allowed_origins:
    - https://app.foxglove.dev
    # messages queued per client; a slower client loses the oldest
    backlog: 256
    # colour scale of the map images: the frame's peak down to this many dB below
    dynamic_range_db: 40.0
    # prefix of the drone's frames
    frame_prefix: ''
    # address the server binds to (loopback)
    host: 127.0.0.1
    # clients served at a time; one more is refused (HTTP 503)
    max_clients: 8
    # render each map at most this often (a fast replay: the view skips, the graph not; 0 = every frame)
    max_image_rate_hz: 10.0
    # which encoder the learned row is (its label)
    model: rd_ra
    # TCP port of the server (0 = any free port)
    port: 8765
    # also write the served streams to this MCAP file
    record: ''
    use_sim_time: false
