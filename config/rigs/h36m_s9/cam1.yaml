image_width: 1000
image_height: 1002
camera_name: '54138969'
camera_matrix:
  rows: 3
  cols: 3
  data: [1145.04940458804, 0.0, 512.541504956548, 0.0, 1143.78109572365, 515.4514869776, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.207098910824901, 0.247775183068982, -0.00142447157470321, -0.000975698859470499, -0.00307515035078854]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [1145.04940458804, 0.0, 512.541504956548, 0.0, 0.0, 1143.78109572365, 515.4514869776, 0.0, 0.0, 0.0, 1.0, 0.0]
