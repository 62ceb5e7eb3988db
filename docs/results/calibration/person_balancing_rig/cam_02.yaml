image_width: 1088
image_height: 1920
camera_name: cam_02
camera_matrix:
  rows: 3
  cols: 3
  data:
  - 1673.729614265625
  - 0.0
  - 534.494567875
  - 0.0
  - 1673.79724121875
  - 963.225891109375
  - 0.0
  - 0.0
  - 1.0
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data:
  - -0.000747609375
  - 0.00213728125
  - 1.51875e-05
  - 4.546875e-06
  - 0.0
rectification_matrix:
  rows: 3
  cols: 3
  data:
  - 1.0
  - 0.0
  - 0.0
  - 0.0
  - 1.0
  - 0.0
  - 0.0
  - 0.0
  - 1.0
projection_matrix:
  rows: 3
  cols: 4
  data:
  - 1673.729614265625
  - 0.0
  - 534.494567875
  - 0.0
  - 0.0
  - 1673.79724121875
  - 963.225891109375
  - 0.0
  - 0.0
  - 0.0
  - 1.0
  - 0.0
