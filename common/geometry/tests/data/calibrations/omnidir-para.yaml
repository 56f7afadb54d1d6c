%YAML 1.2
---
image_width: 800
image_height: 600
K: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 212., 0., 398., 0., 209.5, 303.5, 0., 0., 1. ]
D: !!opencv-matrix
   rows: 1
   cols: 4
   dt: d
   data: [ 0.031, -0.0040000000000000001, -0.00059999999999999995,
       0.00089999999999999998 ]
xi: !!opencv-matrix
   rows: 1
   cols: 1
   dt: d
   data: [ 1. ]
