image_width: 1280
image_height: 720
camera_name: head_camera
camera_matrix:
  rows: 3
  cols: 3
  data: [912.7, 0, 641.3, 0, 913.1, 362.9, 0, 0, 1]
distortion_model: rational_polynomial
distortion_coefficients:
  rows: 1
  cols: 8
  data: [2.1e-01, -1.4e-01, 2e-04, -3e-04, -2.3e-02, 5.6e-01, -2.0e-01, -8.1e-02]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [912.7, 0, 641.3, 0, 0, 913.1, 362.9, 0, 0, 0, 1, 0]
