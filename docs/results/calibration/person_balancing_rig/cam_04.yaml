image_width: 1088
image_height: 1920
camera_name: cam_04
camera_matrix:
  rows: 3
  cols: 3
  data:
  - 1675.234985359375
  - 0.0
  - 540.106201171875
  - 0.0
  - 1675.204223640625
  - 964.0302734375
  - 0.0
  - 0.0
  - 1.0
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data:
  - -0.000744265625
  - 0.002104171875
  - 4.328125e-06
  - 3.109375e-06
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
  - 1675.234985359375
  - 0.0
  - 540.106201171875
  - 0.0
  - 0.0
  - 1675.204223640625
  - 964.0302734375
  - 0.0
  - 0.0
  - 0.0
  - 1.0
  - 0.0
