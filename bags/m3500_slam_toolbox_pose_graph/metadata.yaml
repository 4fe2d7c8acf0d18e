rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 9000000000
  files:
  - duration:
      nanoseconds: 9000000000
    message_count: 15
    path: m3500_slam_toolbox_pose_graph.mcap
    starting_time:
      nanoseconds_since_epoch: 1767225600000000000
  message_count: 15
  relative_file_paths:
  - m3500_slam_toolbox_pose_graph.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1767225600000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 10
    topic_metadata:
      name: /slam_toolbox/pose_graph
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 1
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: slam_toolbox/msg/PoseGraph
      type_description_hash: 
        RIHS01_ab63dbeb06f13fa33255e4a8884c8ae4fbbd90bc7335ac55dddc6c02e56143df
  - message_count: 5
    topic_metadata:
      name: /candidate_paths
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 1
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: visualization_msgs/msg/MarkerArray
      type_description_hash: 
        RIHS01_86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf
  version: 9
