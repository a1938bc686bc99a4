name: monte_carlo
description: >
  Robustness of the regulation MPC: 100 random initial states around the paper's start state, each
  with its own seed of motion-capture noise; success rate and settling-time distribution.
base:
  name: mc_mpc
  model: {preset: paper}
  timing: {duration_s: 20.0}
  x0: {beta: 0.1, s: 0.05, y: 0.12, z: 0.1, alpha: 0.12, r: 0.01, x: 0.2}
  constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
  controller: {type: mpc, horizon: 20, Q: 10.0, R: 0.1}
  metrics: {settling_fraction: 0.05, settling_floor: 0.01}   # 1 cm / 0.01 rad: above the noise-driven wander
  sensors:
    channels: full_state
    noise_std: {r: 0.0005, s: 0.0005, x: 0.0005, y: 0.0005, z: 0.0005, alpha: 0.001, beta: 0.001,
                gamma: 0.001, rdot: 0.005, sdot: 0.005, xdot: 0.005, ydot: 0.005, zdot: 0.005,
                alphadot: 0.002, betadot: 0.002, gammadot: 0.002}
random:
  n: 100
  seed: 1
  vary_seed: true
  axes:
    x0.r: {uniform: [-0.05, 0.05]}
    x0.s: {uniform: [-0.05, 0.05]}
    x0.beta: {uniform: [-0.15, 0.15]}
    x0.gamma: {uniform: [-0.15, 0.15]}
    x0.rdot: {normal: [0.0, 0.1]}
    x0.sdot: {normal: [0.0, 0.1]}
