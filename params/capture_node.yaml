# capture_node: parameters with their defaults (ros2 run radar_repr_ros capture_node --ros-args --params-file THIS)
# keyed /**/capture_node: it applies in any namespace (-r __ns:=/drone1)
/**/capture_node:
  ros__parameters:
    # configure and activate at start (false: wait for lifecycle)
    autostart: true
    # the radar's TI mmWave .cfg (e.g. configs/iwr1443_table1.cfg)
    cfg_file: ''
    # CLI UART baud rate
    cli_baud: 115200
    # serial device of the radar's CLI UART (e.g. /dev/ttyACM0); '' = the radar is configured and started elsewhere
    cli_port: ''
    # UDP config port (the DCA1000's, and this host's)
    dca_config_port: 4096
    # UDP port this host receives the raw data on (0 = any free port, for tests)
    dca_data_port: 4098
    # the DCA1000's IP
    dca_ip: 192.168.33.180
    # radar family: LVDS lanes and byte layout (xwr14xx: 4 lanes; xwr16xx/xwr18xx: 2)
    device: xwr14xx
    # prefix of the ADC frames' frame id, e.g. 'drone1/'
    frame_prefix: ''
    # this host's IP on the DCA1000 link
    host_ip: 192.168.33.30
    # the DCA1000's delay between data packets, us (CONFIG_PACKET_DATA)
    packet_delay_us: 25.0
    # wait this long for a DCA1000 config reply or a CLI answer
    reply_timeout_s: 1.0
    # SO_RCVBUF of the data socket, bytes (capped by net.core.rmem_max)
    socket_buffer: 4194304
    use_sim_time: false
