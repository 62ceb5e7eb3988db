image_width: 1088
image_height: 1920
camera_name: cam_03
camera_matrix:
  rows: 3
  cols: 3
  data:
  - 1681.598388671875
  - 0.0
  - 513.20837403125
  - 0.0
  - 1681.509887703125
  - 955.005126953125
  - 0.0
  - 0.0
  - 1.0
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data:
  - -0.000729765625
  - 0.00215034375
  - -8.46875e-06
  - -8.078125e-06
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
  - 1681.598388671875
  - 0.0
  - 513.20837403125
  - 0.0
  - 0.0
  - 1681.509887703125
  - 955.005126953125
  - 0.0
  - 0.0
  - 0.0
  - 1.0
  - 0.0
