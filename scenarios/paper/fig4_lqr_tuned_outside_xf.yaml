name: fig4_lqr_tuned_outside_xf
description: >
  Fig 4 baseline tuned as the paper did, "until stable despite saturation": R raised from 0.1 I to
  1 I (the paper's recipe; in the yaw-aligned frame R = 0.1 I survives too). Stable, and x settles
  faster than the MPC's (2.7 s against 4.5 s) at a similar peak angle.
seed: 0
model: {preset: paper}
timing: {duration_s: 15.0}
x0: {beta: 0.1, s: 0.05, y: 0.12, z: 0.1, alpha: 0.12, r: 0.01, x: 0.2}
constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
controller: {type: saturated_lqr, Q: 10.0, R: 1.0, saturation: clip}
expect:
  status: ok
  settling_time_s.x: {max: 3.5}
  peak_pendulum_angle_deg: {max: 7.5}
