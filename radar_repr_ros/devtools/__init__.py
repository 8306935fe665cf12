"""Developer tools that read the source tree (stdlib only: no numpy, torch or rclpy)."""
