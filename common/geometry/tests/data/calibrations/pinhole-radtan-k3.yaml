%YAML 1.2
---
image_width: 1280
image_height: 720
K: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 615., 0., 642., 0., 612., 361., 0., 0., 1. ]
D: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0.11, -0.23999999999999999, -0.00029999999999999997,
       0.00050000000000000001, 0.12 ]
