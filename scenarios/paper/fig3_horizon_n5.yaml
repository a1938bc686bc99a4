name: fig3_horizon_n5
description: >
  Fig 3, horizon N = 5 with the paper's DARE terminal cost, from the paper's MPC start state.
  The paper reports N = 3 and 5 unstable; with the DARE terminal cost every N we tried balances
  the MuJoCo plant (see fig3_horizon_pI_n5 for the terminal cost that reproduces the paper).
seed: 0
model: {preset: paper}
timing: {duration_s: 15.0}
x0: {beta: 0.1, s: 0.05, y: 0.12, z: 0.1, alpha: 0.12, r: 0.01, x: 0.2}
constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
controller: {type: mpc, horizon: 5, Q: 10.0, R: 0.1, terminal_cost: dare}
expect:
  status: ok
  max_abs_input_N: {max: 0.100001}
  settling_time_s.x: {max: 5.2}
  peak_pendulum_angle_deg: {max: 7.5}
