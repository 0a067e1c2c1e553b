rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 115000000000
  files:
  - duration:
      nanoseconds: 115000000000
    message_count: 1907
    path: foreign_multi_position_az310_lat10.mcap
    starting_time:
      nanoseconds_since_epoch: 1765000000000500000
  message_count: 1907
  relative_file_paths:
  - foreign_multi_position_az310_lat10.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1765000000000500000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 1151
    topic_metadata:
      name: /gyro/rate
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/Imu
      type_description_hash: 
        RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
  - message_count: 641
    topic_metadata:
      name: /turntable/joint_states
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 115
    topic_metadata:
      name: /fix
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/NavSatFix
      type_description_hash: 
        RIHS01_62223ab3fe210a15976021da7afddc9e200dc9ec75231c1b6a557fc598a65404
  version: 9
