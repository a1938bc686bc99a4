name: fig8_p1
description: >
  Fig 8, terminal weight P = 1 I (Q = 10 I, R = 0.1 I) from the paper's start state.
seed: 0
model: {preset: paper}
timing: {duration_s: 20.0}
x0: {beta: 0.1, s: 0.05, y: 0.12, z: 0.1, alpha: 0.12, r: 0.01, x: 0.2}
constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
controller: {type: mpc, Q: 10.0, R: 0.1, terminal_cost: 1}
expect:
  status: ok
  settling_time_s.x: {max: 6.646}
  settling_time_s.r: {max: 6.14}
  overshoot_pct.x: {max: 6.534861}
  input_total_variation_N: {min: 1.189332, max: 1.564739}
  peak_pendulum_angle_deg: {max: 8.137553}
