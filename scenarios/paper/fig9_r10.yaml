name: fig9_r10
description: >
  Figs 9-10, input weight R = 10 I with Q = P = I from the paper's start state; Fig 10's input smoothness is input_total_variation_N.
seed: 0
model: {preset: paper}
timing: {duration_s: 20.0}
x0: {beta: 0.1, s: 0.05, y: 0.12, z: 0.1, alpha: 0.12, r: 0.01, x: 0.2}
constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
controller: {type: mpc, Q: 1.0, R: 10, terminal_cost: 1.0}
expect:
  status: ok
  settling_time_s.x: {max: 6.25}
  settling_time_s.r: {max: 6.03}
  overshoot_pct.x: {max: 17.226961}
  input_total_variation_N: {min: 0.974261, max: 1.301874}
  peak_pendulum_angle_deg: {max: 8.178971}
