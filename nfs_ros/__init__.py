"""nfs_ros: a two-position FOG north finder for ROS 2 Jazzy.

Layers (imports only go downwards):
  core/       pure math: measurement model, estimators, error model, Allan deviation
  protocols/  pure byte protocols of the devices (no rclpy, no serial)
  transport/  pyserial ownership: reader thread, reconnect
  sim/        the one physics world (rig geometry, gyro noise, turntable stage) and the simulated
              devices speaking the real protocols on pseudo-terminals
  bag/        rosbag2 (MCAP) recording, reading and playback
  nodes/      rclpy nodes: thin translation between messages and the layers above
  cli/        the `./nfs` subcommands
  bench/      the `./nfs bench ...` benchmarks
"""
