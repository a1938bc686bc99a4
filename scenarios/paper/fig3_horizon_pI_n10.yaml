name: fig3_horizon_pI_n10
description: >
  Fig 3 variant, horizon N = 10 with a weak terminal cost P = I: N = 3 and 5 let the pendulum fall,
  N = 10 and 20 balance, which is the pattern the paper reports for its Fig 3.
seed: 0
model: {preset: paper}
timing: {duration_s: 15.0}
x0: {beta: 0.1, s: 0.05, y: 0.12, z: 0.1, alpha: 0.12, r: 0.01, x: 0.2}
constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
controller: {type: mpc, horizon: 10, Q: 10.0, R: 0.1, terminal_cost: 1.0}
expect:
  status: ok
  max_abs_input_N: {max: 0.100001}
  peak_pendulum_angle_deg: {max: 8.0}
  # balanced, but with P = I the position creeps back slowly: x has not settled
  final_abs_error.x: {min: 0.01}   # in 15 s (24 mm left; 0.76 m when the errors were fed in world axes)
