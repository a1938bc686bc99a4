name: fig11_output_mpc_xy_yaw_step
description: >
  The run in the paper's own output-MPC code: x to -1 m, y to +1 m and yaw to +1 rad at 5 s, under
  0.1 N of wind on x and y in [1, 2] s and [10, 15] s, with everyday motion capture (0.2 mm, 0.4 mrad)
  and the realistic-noise tuning. The controllers work in the yaw-aligned frame; before that, this
  run fell as soon as the yaw turned.
seed: 0
model: {preset: paper}
timing: {duration_s: 20.0}
constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
# Motion capture (positions, attitude, pendulum) and a gyro. The paper's set (r, s, x, y, z, yaw and
# the pitch/roll rates) cannot tell a wind force from a steady tilt (rank check, eq. 16), so the
# mocap attitude beta, gamma is measured too.
sensors:
  channels: [r, s, x, y, z, alpha, beta, gamma, betadot, gammadot]
  noise_std: {r: 0.0002, s: 0.0002, x: 0.0002, y: 0.0002, z: 0.0002,
              alpha: 0.0004, beta: 0.0004, gamma: 0.0004, betadot: 0.001, gammadot: 0.001}
controller:
  type: output_mpc
  horizon: 20
  Q: {scale: 10.0, x: 300.0, y: 300.0}   # the paper's 10 I, with the tracked positions weighted up
  R: 1.0
  disturbance_model: wind_force
  # physical Kalman tuning: measurement variances from the sensors; small process noise on the
  # states, 1e-3 N^2 per step on the wind (the paper's Q_KF = R_KF = I is in fig11_output_mpc_paper_kf)
  kalman_Q: {scale: 1.0e-6, d_x: 1.0e-3, d_y: 1.0e-3}
  kalman_R: {r: 4.0e-8, s: 4.0e-8, x: 4.0e-8, y: 4.0e-8, z: 4.0e-8,
             alpha: 1.6e-7, beta: 1.6e-7, gamma: 1.6e-7, betadot: 1.0e-6, gammadot: 1.0e-6}
# 0.1 N is 2 % of the weight: the OTS target tilts the vehicle by 0.02 rad into the wind. The 1 m
# step drives the rotors onto the +-0.1 N band, so the input constraints shape the response.
disturbances:
  - {type: wind, force_N: {x: 0.1, y: 0.1}, windows: [[1.0, 2.0], [10.0, 15.0]]}
references:
  setpoints: [{at_s: 5.0, x: -1.0, y: 1.0, alpha: 1.0}]
expect:
  status: ok
  max_abs_input_N: {max: 0.100001}
  wind_windows.1.end_error_m: {max: 0.003685}
  wind_windows.1.d_hat_settling_s: {max: 1.650001}
  steps.0.settling_time_s.alpha: {max: 4.8684}
  final_abs_error.x: {max: 0.004618}
  final_abs_error.y: {max: 0.002646}
  final_abs_error.alpha: {max: 0.001073}
  controller.ots_infeasible.sum: {max: 0.0}
