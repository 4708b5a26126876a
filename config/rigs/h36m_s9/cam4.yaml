image_width: 1000
image_height: 1002
camera_name: '60457274'
camera_matrix:
  rows: 3
  cols: 3
  data: [1145.51133842318, 0.0, 514.968197319863, 0.0, 1144.77392807652, 501.882018537695, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.198384093827848, 0.218323676298049, -0.00181336200488089, -0.000587205583421232, -0.00894780704152122]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [1145.51133842318, 0.0, 514.968197319863, 0.0, 0.0, 1144.77392807652, 501.882018537695, 0.0, 0.0, 0.0, 1.0, 0.0]
