# As ROS camera_calibration (cameracalibrator.py, monocular) writes ost.yaml
image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [ 430.21554,    0.     ,  306.6396 ,
            0.     ,  430.53169,  227.22819,
            0.     ,    0.     ,    1.     ]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.337317, 0.093317, 0.001, -0.000208, 0.000000]
rectification_matrix:
  rows: 3
  cols: 3
  data: [ 1.,  0.,  0.,
          0.,  1.,  0.,
          0.,  0.,  1.]
projection_matrix:
  rows: 3
  cols: 4
  data: [ 337.41159,    0.     ,  303.48688,    0.     ,
            0.     ,  376.82281,  225.58458,    0.     ,
            0.     ,    0.     ,    1.     ,    0.     ]
