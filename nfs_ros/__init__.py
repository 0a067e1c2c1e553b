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

import os

# One BLAS thread. Our matrices are small (a few dwells) and our long arrays are streamed in
# cache-sized chunks, so BLAS threads never pay; on a robot's shared cores (and on 2-core CI) the
# spinning OpenBLAS workers stole the CPU from the DDS threads and made np.dot 3-13x slower under
# load. setdefault: a user's explicit setting wins. Effective only before numpy is first imported,
# which is the case for every nfs_ros executable (rclpy does not import numpy).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
del _var
