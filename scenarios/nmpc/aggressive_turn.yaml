name: nmpc_aggressive_turn
description: >
  Where the NMPC matters: on the physical preset with an aggressive tuning (x and y weighted 30 times
  the rest, as the paper's own output-MPC run) the vehicle flies 3 m along x while it turns by 3 rad
  (the yaw error acted on limited to 1.5 rad). The linear MPC with the same weights, linearised at
  hover in its yaw frame, falls (tests/test_nmpc.py runs it); the NMPC, whose model carries the
  heading, the tilt and the whole rotor range, balances and arrives.
seed: 0
model: {preset: physical}
timing: {duration_s: 10.0}
constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
references:
  setpoints: [{at_s: 1.0, x: 3.0, alpha: 3.0}]
controller: {type: nmpc, horizon: 20, Q: {scale: 10.0, x: 300.0, y: 300.0}, R: 0.1, max_yaw_error_rad: 1.5}
expect:
  status: ok
  peak_pendulum_angle_deg: {max: 31.828602}
  final_abs_error.x: {max: 0.001}
  final_abs_error.alpha: {max: 0.001349}
  controller.solve_failed.sum: {max: 0.0}
