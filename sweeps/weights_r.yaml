name: weights_r
description: Figs 9-10 as a sweep, input weight R = r I with Q = P = I.
base: paper/fig9_r0.1
grid:
  controller.R: [0.0001, 0.001, 0.01, 0.1, 1.0, 10.0, 100.0]
