# dsp_node: parameters with their defaults (ros2 run radar_repr_ros dsp_node --ros-args --params-file THIS)
# keyed /**/dsp_node: it applies in any namespace (-r __ns:=/drone1)
# read once at start (read-only: restart the node to change it), except those marked (settable at run time)
/**/dsp_node:
  ros__parameters:
    # QoS of the /radar/adc subscription in live mode: reliable, or sensor_data (best-effort driver)
    adc_qos: reliable
    # FFT of the fused DSP engine: numpy (scipy.fft; keeps torch, ~190 MB, out of this process), torch (MKL, ~0.7 ms faster per frame) or auto (torch when importable)
    backend: numpy
    # array calibration of this board (a `radar-repr calibrate` JSON file): every frame's virtual channels are corrected before the maps; '' = the raw channels
    calibration_file: ''
    # CFAR detector: ca (cell averaging) or os (ordered statistic) (settable at run time)
    cfar_method: ca
    # the radar config when no /radar/config is published (a driver that publishes only radar/adc): a RadarConfig .json / .yaml file or a TI mmWave SDK .cfg (xwr14xx); '' = wait for /radar/config.  Given, it wins: a /radar/config that differs is refused (config_conflict, an error logged)
    config_file: ''
    # also publish CFAR detections on /radar/detections (settable at run time)
    detections: false
    # reliable QoS with depth (no frame lost) instead of sensor-data QoS
    evaluation: false
    # CFAR false-alarm probability per cell (settable at run time)
    pfa: 0.0001
    # torch threads of this process, when backend torch loads it (0 = torch's default); at most 4 per CPU this process may use
    threads: 1
    use_sim_time: false
