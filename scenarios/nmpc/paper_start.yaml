name: nmpc_paper_start
description: >
  Where the NMPC does not matter: the paper's Fig 4 start on its +-0.1 N band, the NMPC (SQP-RTI) in
  place of the regulation MPC. It balances as the linear MPC does (fig4_mpc_outside_xf) with a first
  input that differs by what the linear model gets wrong over the horizon (docs: the nonlinear MPC).
seed: 0
model: {preset: paper}
timing: {duration_s: 15.0}
x0: {beta: 0.1, s: 0.05, y: 0.12, z: 0.1, alpha: 0.12, r: 0.01, x: 0.2}
constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
controller: {type: nmpc, horizon: 20, Q: 10.0, R: 0.1}
expect:
  status: ok
  max_abs_input_N: {max: 0.100001}
  saturated_fraction: {min: 0.061}
  settling_time_s.x: {max: 5.2424}
  peak_pendulum_angle_deg: {max: 8.025491}
  max_constraint_violation: {max: 0.0}
  controller.solve_failed.sum: {max: 0.0}
