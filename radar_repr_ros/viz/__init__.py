"""The live view of the graph for Foxglove: map images in dB with the estimates marked, the 3-D
scene, estimate-against-truth traces, the latent and the running metrics.

* :mod:`.render`, :mod:`.truth`, :mod:`.scene3d`: pure numpy (images, rolling ground truth, scene
  boxes, the evaluator's figures), tested without a server;
* :mod:`.view`: :class:`~.view.RadarView`, the Foxglove WebSocket server (``foxglove-sdk``) and
  its channels, with no rclpy (``radar_repr_ros.nodes.viz_node`` is its ROS adapter);
* :mod:`.front`: the port clients connect to, in front of the SDK server (Origin and Host
  checks, the client limit, a shutdown no client can hold up);
* :mod:`.layout`: the shipped Foxglove layout, built with the SDK's layout classes.
"""
