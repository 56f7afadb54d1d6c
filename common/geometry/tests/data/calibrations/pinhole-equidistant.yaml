%YAML 1.2
---
image_width: 800
image_height: 600
K: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 300., 0., 400.5, 0., 301.5, 300.5, 0., 0., 1. ]
D: !!opencv-matrix
   rows: 1
   cols: 4
   dt: d
   data: [ 0.042999999999999997, -0.010999999999999999,
       0.0020999999999999999, -0.00023000000000000001 ]
distortion_model: equidistant
