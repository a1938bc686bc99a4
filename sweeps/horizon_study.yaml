name: horizon_study
description: Fig 3 as a sweep, horizons N with the DARE terminal cost and with P = I, from the paper's start state.
base: paper/fig3_horizon_n20
grid:
  controller.horizon: [1, 2, 3, 5, 10, 20, 30]
  controller.terminal_cost: [dare, 1.0]
