name: fig7_q10
description: >
  Fig 7, state weight Q = 10 I (R = 0.1 I, DARE P) from the paper's start state; the paper plots r, x and beta.
seed: 0
model: {preset: paper}
timing: {duration_s: 20.0}
x0: {beta: 0.1, s: 0.05, y: 0.12, z: 0.1, alpha: 0.12, r: 0.01, x: 0.2}
constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
controller: {type: mpc, Q: 10, R: 0.1}
expect:
  status: ok
  settling_time_s.x: {max: 5.326}
  settling_time_s.r: {max: 5.854}
  overshoot_pct.x: {max: 4.308139}
  input_total_variation_N: {min: 1.225259, max: 1.608649}
  peak_pendulum_angle_deg: {max: 8.114048}
