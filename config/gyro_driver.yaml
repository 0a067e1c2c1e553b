# gyro_driver: KVH DSP-1760 fiber-optic gyro on a serial port -> gyro/rate (sensor_msgs/Imu).
# Keyed /**/gyro_driver: rcl applies it to the node in any namespace (a bare 'gyro_driver:'
# would apply to /gyro_driver only).
/**/gyro_driver:
  ros__parameters:
    port: /dev/ttyUSB0          # read-only. Device path, pty, or pyserial URL (socket://host:port, loop://)
    baud: 921600                # read-only. Line rate; the DSP-1760's RS-422 default
    protocol: kvh_dsp1760       # read-only. Only kvh_dsp1760 so far
    frame_id: nfs_gyro          # read-only. frame_id of gyro/rate (the platform frame; x = sensitive axis)
    autostart: true             # read-only. Configure and activate at start-up (no lifecycle manager here)
    data_rate_hz: 1000          # =dr: 1, 5, 10, 25, 50, 100, 250, 500, 750 or 1000 frames/s
    rotation_format: RATE       # =rotfmt: RATE (rate) or DELTA (incremental angle per frame)
    rotation_units: RAD         # =rotunits: RAD or DEG
    axis: 2                     # which gyro field is the sensitive axis (DSP-1760: the third, 2)
    scale_factor: 1.0           # nominal scale factor applied to the rate (1.0 = as sent)
    configure_device: true      # send =config,1 / =rotfmt / =rotunits / =dr / =config,0 on configure
    arw_deg_per_sqrt_h: 0.012   # angle random walk, °/√h: sets angular_velocity_covariance[0] = ARW²·rate
    reconnect_max: 2.0          # s, longest wait between attempts to reopen a vanished port
    port_wait_timeout: 30.0     # s configure waits for a missing port (udev at boot); 0: fail at once
    read_timeout: 0.05          # s, longest blocking read (how fast the reader notices a stop)
    batch_interval: 0.005       # s, least time between reads: 5 frames a read at 1 kHz (half the CPU), +5 ms latency
