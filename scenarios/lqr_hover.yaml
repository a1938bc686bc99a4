name: lqr_hover
description: >
  LQR (Q = 10 I, R = 0.1 I) balances the paper's small initial offset (r = 0.01 m, x = 0.2 m)
  on the MuJoCo plant, paper preset, perfect full-state sensor.
seed: 0
model:
  preset: paper
timing:
  duration_s: 10.0
  ctrl_dt_s: 0.1
x0: {r: 0.01, x: 0.2}
controller:
  type: lqr
  Q: 10.0
  R: 0.1
constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
expect:
  status: ok
  settling_time_s.x: {max: 6.0}
  settling_time_s.r: {max: 6.0}
  peak_pendulum_angle_deg: {max: 5.0}
  saturated_fraction: {max: 0.0}
  final_abs_error.x: {max: 0.005}
