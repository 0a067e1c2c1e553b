# turntable: Zaber ASCII rotary stage -> turntable/joint_states, service turntable/rotate.
# Keyed /**/turntable: rcl applies it to the node in any namespace (a bare 'turntable:'
# would apply to /turntable only).
/**/turntable:
  ros__parameters:
    port: /dev/ttyUSB2          # read-only. Device path, pty, or pyserial URL
    baud: 115200                # read-only. Zaber ASCII default line rate
    protocol: zaber_ascii       # read-only. Zaber ASCII protocol
    frame_id: nfs_turntable_base  # read-only. Frame of the fixed part of the turntable
    autostart: true             # read-only. Configure and activate at start-up
    joint_name: nfs_turntable_joint  # read-only. The joint in joint_states (CONTRACT §2)
    device_address: 1           # Zaber device number on the daisy chain
    axis: 1                     # Zaber axis number
    counts_per_revolution: 1536000  # microsteps per turn of the stage (see its datasheet)
    direction: 1                # +1: positive counts turn counter-clockwise seen from above; -1 otherwise
    min_angle_deg: -360.0       # rotate refuses targets below this
    max_angle_deg: 360.0        # ... and above this (cable wrap)
    default_timeout: 30.0       # s, move timeout when a request gives timeout 0
    stall_timeout: 1.0          # s busy with an unchanged angle that counts as a stall
    position_tolerance_deg: 0.01  # arrival tolerance
    poll_rate_hz: 20.0          # position polls per second; each is published (>= 10 Hz)
    moving_poll_rate_hz: 100.0  # ... while a move is under way (the dwells end and start on these)
    reply_timeout: 0.5          # s to wait for the controller's reply to a command
    use_checksum: true          # append and require Zaber checksums (comm.checksum 1)
    reconnect_max: 2.0          # s, longest wait between attempts to reopen a vanished port
    port_wait_timeout: 30.0     # s configure waits for a missing port (udev at boot); 0: fail at once
    read_timeout: 0.05          # s, longest blocking read
    batch_interval: 0.0         # s, least time between reads (0: replies read at once)
