name: fig5_lqr_inside_xf
description: >
  Fig 5, lqr from the small offset r = 0.01 m, x = 0.2 m, inside X_f (the LQR trajectory never meets
  a constraint): MPC and saturated LQR give the same inputs.
seed: 0
model: {preset: paper}
timing: {duration_s: 15.0}
x0: {r: 0.01, x: 0.2}
constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
controller: {type: saturated_lqr, Q: 10.0, R: 0.1}
expect:
  status: ok
  saturated_fraction: {max: 0.0}
  settling_time_s.x: {max: 5.6}
  peak_pendulum_angle_deg: {max: 2.0}
