"""The orchestrator's parts, one concern per module; the node is nfs_ros/nodes/orchestrator.py.

ROS-free (plain Python over the ports; they run under a simulator or a test without rclpy):
    ports     the Phase of a fix and the small protocols the sequence runs over: the turntable,
              the device streams (and the tick that paces the sequence), the status sink
    requests  a FindNorth request validated against the configuration (FixRequest)
    run       one fix in progress (FixRun: segmenter, recorder) and the
              arrival statistics of a stream (StreamStats)
    guards    the checks that end a fix with a reason (cancel, streams, tilt, disturbance)
    vehicle   a core Fix expressed for the vehicle axis (the boresight applied)
    sequence  the fix itself as async code: move, settle, dwell, solve, go home; and passive mode
ROS side (rclpy; the node's adapters):
    intake     lossless batched draining of the 1 kHz subscriptions on a thread of their own
    streams    the intake node and its subscriptions: decode, record, feed the run (StreamsPort)
    turntable  the `turntable/rotate` client and the 20 Hz tick (TurntablePort)
    outputs    the publishers of `heading`, `heading/imu`, `heading/pose` and `status`
    recording  the bag of a fix: which topics, with the QoS their publishers offer
    diagnostics  the north finder's DiagnosticStatus
"""
