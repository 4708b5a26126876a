# Invalid: an intrinsics URL scheme camera_info_manager does not have here.
world_frame: world
cameras:
  - name: left
    image_topic: /left/image_raw
    camera_info_topic: /left/camera_info
    frame_id: left_optical_frame
    intrinsics: http://example.com/left.yaml
    pose: {translation: [1.0, 0.0, 1.5], rotation: [0.5, 0.5, -0.5, -0.5]}
  - name: right
    image_topic: /right/image_raw
    camera_info_topic: /right/camera_info
    frame_id: right_optical_frame
    intrinsics: calib/right.yaml
    pose: {translation: [-1.0, 0.0, 1.5], rotation: [-0.5, 0.5, -0.5, 0.5]}
pairs: [[left, right]]
