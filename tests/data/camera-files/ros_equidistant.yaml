image_width: 848
image_height: 800
camera_name: t265_fisheye1
camera_matrix:
  rows: 3
  cols: 3
  data: [286.18, 0, 416.94, 0, 286.39, 403.61, 0, 0, 1]
distortion_model: equidistant
distortion_coefficients:
  rows: 1
  cols: 4
  data: [-0.0113, 0.0498, -0.0477, 0.0091]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [286.18, 0, 416.94, 0, 0, 286.39, 403.61, 0, 0, 0, 1, 0]
