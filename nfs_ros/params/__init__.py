"""Parameters of every node: their specs (names, types, ranges) and parameter-file checking.

Pure Python (PyYAML): no rclpy, so replay and the command line check a file without ROS.
"""
