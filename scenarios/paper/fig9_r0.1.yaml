name: fig9_r0.1
description: >
  Figs 9-10, input weight R = 0.1 I with Q = P = I from the paper's start state; Fig 10's input smoothness is input_total_variation_N.
seed: 0
model: {preset: paper}
timing: {duration_s: 20.0}
x0: {beta: 0.1, s: 0.05, y: 0.12, z: 0.1, alpha: 0.12, r: 0.01, x: 0.2}
constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
controller: {type: mpc, Q: 1.0, R: 0.1, terminal_cost: 1.0}
expect:
  status: ok
  settling_time_s.x: {max: 6.404}
  settling_time_s.r: {max: 6.096}
  overshoot_pct.x: {max: 6.194474}
  input_total_variation_N: {min: 1.159822, max: 1.528671}
  peak_pendulum_angle_deg: {max: 8.133883}
