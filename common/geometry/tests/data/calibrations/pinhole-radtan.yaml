%YAML 1.2
---
image_width: 800
image_height: 600
K: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 402.5, 0., 401., 0., 398.75, 299., 0., 0., 1. ]
D: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.28000000000000003, 0.070000000000000007,
       0.0011999999999999999, -0.00080000000000000004, 0. ]
