# encoder_node: parameters with their defaults (ros2 run radar_repr_ros encoder_node --ros-args --params-file THIS)
# keyed /**/encoder_node: it applies in any namespace (-r __ns:=/drone1)
# read once at start (read-only: restart the node to change it), except those marked (settable at run time)
/**/encoder_node:
  ros__parameters:
    # QoS of the /radar/adc subscription in live mode (chirp models): reliable or sensor_data
    adc_qos: reliable
    # DSP backend when the node computes maps from ADC itself
    backend: auto
    # the radar config when no /radar/config is published (a driver that publishes only radar/adc): a RadarConfig .json / .yaml file or a TI mmWave SDK .cfg (xwr14xx); '' = wait for /radar/config.  Given, it wins: a /radar/config that differs is refused (config_conflict, an error logged)
    config_file: ''
    # torch device: cpu, cuda or auto
    device: cpu
    # reliable QoS with depth (no frame lost) instead of sensor-data QoS
    evaluation: false
    # auto: maps from dsp_node (rd, ra, rd_ra) or ADC (chirp models); adc: always ADC
    input: auto
    # encoder: rd (RDVAE), ra (RAVAE), chirp (CVAE), chirp_fft (CVAE+FFT) or rd_ra (RD+RAVAE: both maps)
    model: rd_ra
    # auto: ONNX Runtime for the shipped export or a .onnx file (no torch in this process: ~190 MB less memory, latents within ~1e-5 of torch), else torch; torch: training's own network, bit-identical to radar-repr evaluate; onnx
    runtime: auto
    # threads of the network's runtime (torch or ONNX Runtime; 0 = its default); at most 4 per CPU this process may use
    threads: 1
    use_sim_time: false
    # encoder weights: '' = the shipped ones, a .safetensors file (torch) or a .onnx file of radar-repr export-onnx (ONNX Runtime)
    weights: ''
