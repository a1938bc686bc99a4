name: fig4_lqr_same_weights_outside_xf
description: >
  Fig 4 baseline, saturated ("constrained") LQR with the MPC's own weights (Q = 10 I, R = 0.1 I) from
  the same start state: saturates at once, but balances in the yaw-aligned frame (it fell in 1.3 s
  while the errors were fed in world axes with the start yaw of 0.12 rad).
seed: 0
model: {preset: paper}
timing: {duration_s: 15.0}
x0: {beta: 0.1, s: 0.05, y: 0.12, z: 0.1, alpha: 0.12, r: 0.01, x: 0.2}
constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
controller: {type: saturated_lqr, Q: 10.0, R: 0.1, saturation: clip}
expect:
  status: ok
  settling_time_s.x: {max: 6.5}
  peak_pendulum_angle_deg: {max: 9.5}
  saturated_fraction: {min: 0.03}
