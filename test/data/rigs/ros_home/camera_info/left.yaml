# camera_calibration_parsers format, found as file://${ROS_HOME}/camera_info/${NAME}.yaml (calibration_urls.yaml).
image_width: 640
image_height: 480
camera_name: left_serial
camera_matrix:
  rows: 3
  cols: 3
  data: [520.0, 0.0, 320.5, 0.0, 519.0, 239.0, 0.0, 0.0, 1.0]
distortion_model: rational_polynomial
distortion_coefficients:
  rows: 1
  cols: 8
  data: [0.2, -0.05, 0.001, -0.0005, 0.01, 0.5, -0.02, 0.004]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [510.0, 0.0, 318.5, 0.0, 0.0, 508.0, 241.0, 0.0, 0.0, 0.0, 1.0, 0.0]
