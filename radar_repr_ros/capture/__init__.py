"""Live capture from a TI radar through a DCA1000EVM (pure core: no rclpy, no torch).

* :mod:`~radar_repr_ros.capture.dca1000`: the DCA1000's UDP packets (config requests and
  replies, raw data datagrams).
* :mod:`~radar_repr_ros.capture.layout`: one frame of device bytes <-> the package's int16 I/Q
  cube ``(C, V, S, 2)`` for ``xwr14xx`` (4 LVDS lanes) and ``xwr16xx``/``xwr18xx`` (2 lanes).
* :mod:`~radar_repr_ros.capture.assembler`: datagrams -> complete frames (loss accounting,
  reordering within a window, drift-following stamps), fed ``(arrival_s, datagram)``.
* :mod:`~radar_repr_ros.capture.udp`: the config client and the data receiver (sockets only).
* :mod:`~radar_repr_ros.capture.fake`: a fake DCA1000 (config responder, impaired streamer).

docs/capture.md states the packet and frame rules and the counters.
"""
