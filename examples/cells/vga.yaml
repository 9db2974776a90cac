# A VGA camera (ROS camera_info): 640 x 480, f = 600 px, principal point at the image centre,
# an ideal lens (no distortion: with k1 = -0.05 AprilTag's straight-edge quad fit misplaces the
# corners by up to 0.4 px, above the 0.3 px the cell's tests allow). Used by the example cells.
image_width: 640
image_height: 480
camera_name: virtual_vga
camera_matrix:
  rows: 3
  cols: 3
  data: [600.0, 0.0, 319.5, 0.0, 600.0, 239.5, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.0, 0.0, 0.0, 0.0, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [600.0, 0.0, 319.5, 0.0, 0.0, 600.0, 239.5, 0.0, 0.0, 0.0, 1.0, 0.0]
