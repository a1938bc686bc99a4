name: nmpc_one_period_late
description: >
  Where the NMPC matters: the paper's band (+-0.1 N) at its 10 Hz with one period (0.1 s) of latency,
  from the paper's start turned to a heading of 0.5 rad (the vehicle's initial tilt is a body angle, so
  it now works against the pendulum's offset). The linear MPC, with the same weights, horizon and
  latency predictor, falls; the NMPC balances and settles. This is one draw at the edge: with sensor
  noise, 1 in 10 seeds fells the NMPC here too (IPOPT holds them all), mapped over headings and seeds
  in docs/explanation/nmpc.md.
seed: 0
model: {preset: paper}
timing: {duration_s: 10.0, ctrl_dt_s: 0.1, latency_steps: 1}
x0: {beta: 0.1, s: 0.05, y: 0.12, z: 0.1, alpha: 0.62, r: 0.01, x: 0.2}
references:
  setpoints:
    - {at_s: 0.0, alpha: 0.5}
constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
controller: {type: nmpc, horizon: 20, Q: 10.0, R: 0.1}
expect:
  status: ok
  peak_pendulum_angle_deg: {max: 19.266244}
  settling_time_s.x: {max: 7.3764}
  final_abs_error.x: {max: 0.001136}
  controller.solve_failed.sum: {max: 0.0}
