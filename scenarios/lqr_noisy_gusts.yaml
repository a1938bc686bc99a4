name: lqr_noisy_gusts
description: >
  LQR on noisy full-state measurements (motion-capture-grade noise, a gyro bias, 2 % dropout) under
  seeded gusts and a 1 s constant side wind; physical preset. Shows the sensor and disturbance models.
seed: 7
model:
  preset: physical
timing:
  duration_s: 15.0
x0: {r: 0.01, x: 0.2}
controller:
  type: lqr
  Q: 10.0
  R: 0.1
sensors:
  channels: full_state
  noise_std: {r: 0.001, s: 0.001, x: 0.001, y: 0.001, z: 0.001, alpha: 0.002, beta: 0.002, gamma: 0.002,
              rdot: 0.01, sdot: 0.01, xdot: 0.01, ydot: 0.01, zdot: 0.01,
              alphadot: 0.005, betadot: 0.005, gammadot: 0.005}
  bias: {betadot: 0.002}
  dropout_prob: 0.02
disturbances:
  - type: gust
    std_N: {x: 0.02, y: 0.02, z: 0.01}
    tau_s: 0.5
  - type: wind
    force_N: {x: 0.05}
    windows: [[5.0, 6.0]]
expect:
  status: ok
  peak_pendulum_angle_deg: {max: 5.0}
  rms_tracking_error_m: {max: 0.15}
  saturated_fraction: {max: 0.0}
