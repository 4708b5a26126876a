image_width: 1000
image_height: 1000
camera_name: '55011271'
camera_matrix:
  rows: 3
  cols: 3
  data: [1149.67569986785, 0.0, 508.848621645943, 0.0, 1147.59161666764, 508.064917088557, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.194213629607385, 0.240408539138292, -0.0027408943961907, -0.001619026613787, 0.00681997559022603]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [1149.67569986785, 0.0, 508.848621645943, 0.0, 0.0, 1147.59161666764, 508.064917088557, 0.0, 0.0, 0.0, 1.0, 0.0]
