# Invalid: the intrinsics path is a directory.
world_frame: world
cameras:
  - name: left
    image_topic: /left/image_raw
    camera_info_topic: /left/camera_info
    frame_id: left_optical_frame
    intrinsics:
      image_width: 640
      image_height: 480
      camera_matrix: {rows: 3, cols: 3, data: [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]}
      distortion_model: plumb_bob
      distortion_coefficients: {rows: 1, cols: 5, data: [-0.1, 0.01, 0.0, 0.0, 0.0]}
    pose: {translation: [1.0, 0.0, 1.5], rotation: [0.5, 0.5, -0.5, -0.5]}
  - name: right
    image_topic: /right/image_raw
    camera_info_topic: /right/camera_info
    frame_id: right_optical_frame
    intrinsics: calib
    pose: {translation: [-1.0, 0.0, 1.5], rotation: [-0.5, 0.5, -0.5, 0.5]}
pairs: [[left, right]]
