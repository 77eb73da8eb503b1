rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 10000949456
  files:
  - duration:
      nanoseconds: 10000949456
    message_count: 2400
    path: case3.mcap
    starting_time:
      nanoseconds_since_epoch: 1765000000001074033
  message_count: 2400
  relative_file_paths:
  - case3.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1765000000001074033
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 1000
    topic_metadata:
      name: /kew/iru
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/Imu
      type_description_hash: 
        RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
  - message_count: 1400
    topic_metadata:
      name: /kew/valve_cmd
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  version: 9
