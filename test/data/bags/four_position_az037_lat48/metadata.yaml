rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 98801000000
  starting_time:
    nanoseconds_since_epoch: 1765000000000500000
  message_count: 1836
  topics_with_message_count:
  - topic_metadata:
      name: /nfs/gyro/rate
      type: sensor_msgs/msg/Imu
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 2000
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
    message_count: 989
  - topic_metadata:
      name: /nfs/turntable/joint_states
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 2000
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
    message_count: 549
  - topic_metadata:
      name: /nfs/inclinometer/tilt
      type: sensor_msgs/msg/Imu
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 2000
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
    message_count: 198
  - topic_metadata:
      name: /nfs/fix
      type: sensor_msgs/msg/NavSatFix
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 2000
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_62223ab3fe210a15976021da7afddc9e200dc9ec75231c1b6a557fc598a65404
    message_count: 99
  - topic_metadata:
      name: /nfs/heading
      type: nfs_interfaces/msg/NorthFix
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 1
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_14ab4312026c32f371d0079302dcc392c6c8cd3c9217381ca29cb66b65ae7717
    message_count: 1
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - four_position_az037_lat48.mcap
  files:
  - path: four_position_az037_lat48.mcap
    starting_time:
      nanoseconds_since_epoch: 1765000000000500000
    duration:
      nanoseconds: 98801000000
    message_count: 1836
  custom_data:
    nfs_ros.version: 0.1.0
    nfs_ros.params: '{"bag_dir": "bags", "boresight_offset_deg": 0.0, "disturbance.chunk_time":
      1.0, "disturbance.threshold_sigma": 6.0, "disturbance.tilt_change_deg": 0.02,
      "dwell_time": 30.0, "frame_id": "base_link", "gyro.arw_deg_per_sqrt_h": 0.012,
      "gyro.bias_instability_deg_per_h": 0.05, "gyro.drift_rate_sigma_deg_per_h_per_h":
      0.0, "gyro.expected_rate_hz": 0.0, "gyro.rate_random_walk_deg_per_h_per_sqrt_h":
      0.0, "gyro.scale_factor_error_ppm": 100.0, "latitude_deg": null, "latitude_sigma_deg":
      0.01, "max_fix_time": 3600.0, "max_time": 0.0, "min_dwell": 0.5, "multi_position.count":
      6, "navsat_topic": "/fix", "passive": false, "passive_idle_time": 2.0, "passive_start_timeout":
      30.0, "record": true, "resolve_quadrant": true, "rotate_timeout": 60.0, "scheme":
      "four_position", "settle_from_data": true, "settle_time": 2.0, "startup_wait":
      20.0, "stationary_tolerance_deg": 0.001, "stream_timeout": 2.0, "target_sigma_deg":
      0.0, "tilt.bias_sigma_deg": 0.05, "tilt.limit_deg": 3.0, "tilt.misalignment_deg":
      0.1, "tilt.required": true, "tilt.scale_factor_error_ppm": 2000.0, "tilt.sigma_deg":
      0.005, "turntable.index_sigma_deg": 0.005, "turntable.zero_sigma_deg": 0.0,
      "world_frame_id": "map"}'
    nfs_ros.request: '{"dwell_time": 20.0, "latitude": 0.8377580409572782, "latitude_source":
      "simulated", "scheme": "four_position", "scheme_given": true}'
    nfs_ros.plan: '[{"angle_deg": 0.0, "dwell_s": 20.0, "role": "main"}, {"angle_deg":
      90.0, "dwell_s": 20.0, "role": "main"}, {"angle_deg": 180.0, "dwell_s": 20.0,
      "role": "main"}, {"angle_deg": 270.0, "dwell_s": 20.0, "role": "main"}]'
    nfs_ros.recording: complete
  ros_distro: jazzy
