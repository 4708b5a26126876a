# Valid: intrinsics as camera_info_manager URLs. The tests (C++ and Python) set
# ROS_HOME=test/data/rigs/ros_home and ROS_PACKAGE_PATH=<source tree>.
world_frame: world
cameras:
  - name: left
    image_topic: /left/image_raw
    camera_info_topic: /left/camera_info
    frame_id: left_optical_frame
    intrinsics: file://${ROS_HOME}/camera_info/${NAME}.yaml
    pose: {translation: [1.0, 0.0, 1.5], rotation: [0.5, 0.5, -0.5, -0.5]}
  - name: right
    image_topic: /right/image_raw
    camera_info_topic: /right/camera_info
    frame_id: right_optical_frame
    intrinsics: package://transfusion_pose/test/data/rigs/calib/${NAME}.yaml
    pose: {translation: [-1.0, 0.0, 1.5], rotation: [-0.5, 0.5, -0.5, 0.5]}
pairs: [[left, right]]
