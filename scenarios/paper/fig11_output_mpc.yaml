name: fig11_output_mpc
description: >
  Figs 11-13, output MPC with a Kalman filter, wind-force disturbance states and optimal target
  selection: 0.1 N of wind on x and y during [1, 2] s and [10, 15] s, a 1 m step on x at 5 s.
  Lab-grade motion capture and a fast tuning: the error returns below 1 cm within both windows.
seed: 0
model: {preset: paper}
timing: {duration_s: 20.0}
constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
# Motion capture (positions, attitude, pendulum) and a gyro. The paper's set (r, s, x, y, z, yaw and
# the pitch/roll rates) cannot tell a wind force from a steady tilt (rank check, eq. 16), so the
# mocap attitude beta, gamma is measured too. Noise: lab-grade mocap (20 um, 0.04 mrad per 10 Hz
# sample, e.g. a 200 Hz system averaged over each control period). Rejecting a 1 s gust needs
# it: with 10x the noise (fig11_output_mpc_realistic_noise) no tuning we found both survives the
# noise and returns below 1 cm within 1 s (README, "Output MPC").
sensors:
  channels: [r, s, x, y, z, alpha, beta, gamma, betadot, gammadot]
  noise_std: {r: 2.0e-5, s: 2.0e-5, x: 2.0e-5, y: 2.0e-5, z: 2.0e-5,
              alpha: 4.0e-5, beta: 4.0e-5, gamma: 4.0e-5, betadot: 1.0e-4, gammadot: 1.0e-4}
controller:
  type: output_mpc
  horizon: 20
  # fast tuning (random searches over ~1000 weightings, kept only if robust over seeds 0-9 and the
  # altitude stays within 20 cm in the 1 m step): positions and their rates weighted up
  Q: {scale: 1.6, x: 2300.0, y: 2300.0, xdot: 700.0, ydot: 700.0, r: 15.0, s: 15.0, beta: 1.8, gamma: 1.8,
      z: 650.0, alpha: 20.0}
  R: 1.3
  disturbance_model: wind_force
  # physical Kalman tuning: measurement variances from the sensors, 2.5e-3 N^2 per step on the wind
  # (the paper's Q_KF = R_KF = I is in fig11_output_mpc_paper_kf)
  kalman_Q: {scale: 3.6e-8, d_x: 2.5e-3, d_y: 2.5e-3}
  kalman_R: {r: 4.0e-10, s: 4.0e-10, x: 4.0e-10, y: 4.0e-10, z: 4.0e-10,
             alpha: 1.6e-9, beta: 1.6e-9, gamma: 1.6e-9, betadot: 1.0e-8, gammadot: 1.0e-8}
# 0.1 N is 2 % of the weight: the OTS target tilts the vehicle by 0.02 rad into the wind. Rejecting
# it within 1 s and the 1 m step drive the rotors onto the +-0.1 N band (in ~13 % of the steps), so
# the input constraints shape the response.
disturbances:
  - {type: wind, force_N: {x: 0.1, y: 0.1}, windows: [[1.0, 2.0], [10.0, 15.0]]}
references:
  setpoints: [{at_s: 5.0, x: 1.0}]
expect:
  status: ok
  max_abs_input_N: {max: 0.100001}
  saturated_fraction: {min: 0.112}
  wind_windows.0.peak_error_m: {min: 0.011606, max: 0.014187}
  wind_windows.0.end_error_m: {max: 0.00835}
  wind_windows.0.recovery_time_s: {max: 0.908601}
  wind_windows.1.peak_error_m: {max: 0.014488}
  wind_windows.1.end_error_m: {max: 0.000234}
  wind_windows.1.recovery_time_s: {max: 0.847001}
  wind_windows.1.d_hat_reach_s: {max: 0.330001}
  final_abs_error.x: {max: 0.001105}
  final_abs_error.y: {max: 0.001049}
  peak_pendulum_angle_deg: {max: 11.449195}
  max_abs_error.z: {max: 0.115349}
  controller.ots_infeasible.sum: {max: 0.0}
