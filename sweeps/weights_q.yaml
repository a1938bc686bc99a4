name: weights_q
description: Fig 7 as a sweep, state weight Q = q I (R = 0.1 I, DARE P).
base: paper/fig7_q10
grid:
  controller.Q: [0.001, 0.01, 0.1, 1.0, 10.0, 100.0, 1000.0]
