name: weights_p
description: Fig 8 as a sweep, terminal weight P = p I (Q = 10 I, R = 0.1 I).
base: paper/fig8_p10
grid:
  controller.terminal_cost: [0.01, 0.1, 1.0, 10.0, 100.0, 1000.0, 10000.0]
