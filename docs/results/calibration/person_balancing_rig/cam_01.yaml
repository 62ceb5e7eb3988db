image_width: 1088
image_height: 1920
camera_name: cam_01
camera_matrix:
  rows: 3
  cols: 3
  data:
  - 1681.244873046875
  - 0.0
  - 532.97369384375
  - 0.0
  - 1681.075439453125
  - 948.137390140625
  - 0.0
  - 0.0
  - 1.0
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data:
  - -0.000721609375
  - 0.002187234375
  - 9.5e-06
  - 1.078125e-05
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
  - 1681.244873046875
  - 0.0
  - 532.97369384375
  - 0.0
  - 0.0
  - 1681.075439453125
  - 948.137390140625
  - 0.0
  - 0.0
  - 0.0
  - 1.0
  - 0.0
