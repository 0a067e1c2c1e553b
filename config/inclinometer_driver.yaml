# inclinometer_driver: Jewell DMH dual-axis inclinometer -> inclinometer/tilt (sensor_msgs/Imu).
# Keyed /**/inclinometer_driver: rcl applies it to the node in any namespace (a bare 'inclinometer_driver:'
# would apply to /inclinometer_driver only).
/**/inclinometer_driver:
  ros__parameters:
    port: /dev/ttyUSB1          # read-only. Device path, pty, or pyserial URL
    baud: 115200                # read-only. Line rate (the DMH's baud is set by command 0x0B)
    protocol: jewell_dmh        # read-only. The "0x68" binary protocol of the DMH series
    frame_id: nfs_platform      # read-only. frame_id of inclinometer/tilt (the turntable platform)
    autostart: true             # read-only. Configure and activate at start-up
    address: 1                  # device address on the RS-422 bus
    output_code: 1              # command 0x0C automatic output: 1 = 5 Hz (confirmed); 2..6 = 10/20/25/50/100 Hz (unconfirmed)
    noise_deg: 0.002            # 1σ noise of one reading, degrees: sets the roll/pitch variances
    reconnect_max: 2.0          # s, longest wait between attempts to reopen a vanished port
    port_wait_timeout: 30.0     # s configure waits for a missing port (udev at boot); 0: fail at once
    read_timeout: 0.05          # s, longest blocking read
    batch_interval: 0.0         # s, least time between reads (0: read as soon as bytes come)
