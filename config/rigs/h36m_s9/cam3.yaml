image_width: 1000
image_height: 1000
camera_name: '58860488'
camera_matrix:
  rows: 3
  cols: 3
  data: [1149.14071676148, 0.0, 519.815837182153, 0.0, 1148.7989685676, 501.402658888552, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.208338188251856, 0.255488007488945, -0.000759999321030303, 0.00148438698385668, -0.00246049749891915]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [1149.14071676148, 0.0, 519.815837182153, 0.0, 0.0, 1148.7989685676, 501.402658888552, 0.0, 0.0, 0.0, 1.0, 0.0]
