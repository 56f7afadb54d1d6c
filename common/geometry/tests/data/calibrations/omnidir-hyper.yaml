%YAML 1.2
---
image_width: 800
image_height: 600
K: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 181.25, 0.75, 402.5, 0., 176.5, 297.25, 0., 0., 1. ]
D: !!opencv-matrix
   rows: 1
   cols: 4
   dt: d
   data: [ -0.051999999999999998, 0.010999999999999999,
       0.0012999999999999999, -0.00069999999999999999 ]
xi: !!opencv-matrix
   rows: 1
   cols: 1
   dt: d
   data: [ 0.90000000000000002 ]
