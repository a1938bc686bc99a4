name: xn_basin_r_rdot
description: >
  The empirical basin of Fig 1 through the sweep engine, the Fig 4 MPC run on MuJoCo from a 20 x 20
  grid of (r, rdot); compare with `quadpend analyze xn paper/fig4_mpc_outside_xf --slice r,rdot --exact`.
base:
  name: basin
  model: {preset: paper}
  timing: {duration_s: 10.0}
  constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
  controller: {type: mpc, horizon: 20, Q: 10.0, R: 0.1}
grid:
  x0.r: [-0.38, -0.34, -0.3, -0.26, -0.22, -0.18, -0.14, -0.1, -0.06, -0.02, 0.02, 0.06, 0.1, 0.14, 0.18, 0.22, 0.26, 0.3, 0.34, 0.38]
  x0.rdot: [-2.0, -1.79, -1.58, -1.37, -1.16, -0.95, -0.74, -0.53, -0.32, -0.11, 0.11, 0.32, 0.53, 0.74, 0.95, 1.16, 1.37, 1.58, 1.79, 2.0]
