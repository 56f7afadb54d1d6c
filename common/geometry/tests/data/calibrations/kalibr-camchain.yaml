# A Kalibr camchain.yaml (two cameras), the values of distortion.json's omnidir-para and
# pinhole-equidistant cases.
cam0:
  T_cam_imu:
  - [1.0, 0.0, 0.0, 0.0]
  - [0.0, 1.0, 0.0, 0.0]
  - [0.0, 0.0, 1.0, 0.0]
  - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: [1]
  camera_model: omni
  distortion_coeffs: [0.031, -0.004, -0.0006, 0.0009]
  distortion_model: radtan
  intrinsics: [1.0, 212.0, 209.5, 398.0, 303.5]
  resolution: [800, 600]
  rostopic: /cam0/image_raw
cam1:
  camera_model: pinhole
  distortion_coeffs: [0.043, -0.011, 0.0021, -0.00023]
  distortion_model: equidistant
  intrinsics: [300.0, 301.5, 400.5, 300.5]
  resolution: [800, 600]
  rostopic: /cam1/image_raw
