%YAML 1.2
---
image_width: 1280
image_height: 960
K: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 320., -0.40000000000000002, 640.5, 0., 318.5, 480.25, 0., 0.,
       1. ]
D: !!opencv-matrix
   rows: 1
   cols: 4
   dt: d
   data: [ -0.20999999999999999, 0.059999999999999998,
       0.00020000000000000001, 0.00040000000000000002 ]
xi: !!opencv-matrix
   rows: 1
   cols: 1
   dt: d
   data: [ 0.80000000000000004 ]
