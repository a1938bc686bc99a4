name: fig4_mpc_outside_xf
description: >
  Fig 4, regulation MPC (N = 20, Q = 10 I, R = 0.1 I, DARE P) from the paper's start state, which is
  outside X_f (the LQR input -K x0 leaves the +-0.1 N band). Balances within the band.
seed: 0
model: {preset: paper}
timing: {duration_s: 15.0}
x0: {beta: 0.1, s: 0.05, y: 0.12, z: 0.1, alpha: 0.12, r: 0.01, x: 0.2}
constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
controller: {type: mpc, horizon: 20, Q: 10.0, R: 0.1}
expect:
  status: ok
  max_abs_input_N: {max: 0.100001}
  saturated_fraction: {min: 0.01}
  settling_time_s.x: {max: 5.0}
  peak_pendulum_angle_deg: {max: 7.5}
  max_constraint_violation: {max: 0.0}
  controller.qp_failed.sum: {max: 0}
