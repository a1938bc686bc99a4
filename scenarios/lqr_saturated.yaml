name: lqr_saturated
description: >
  The paper's "constrained LQR": LQR (Q = 10 I, R = 0.1 I) saturated to the +-0.1 N band, from a
  larger pendulum offset (r = 0.04 m). The band is hit during the first swing and the loop survives.
seed: 0
model:
  preset: paper
timing:
  duration_s: 12.0
x0: {r: 0.04}
controller:
  type: saturated_lqr
  Q: 10.0
  R: 0.1
  saturation: clip
expect:
  status: ok
  saturated_fraction: {min: 0.005, max: 0.05}
  peak_pendulum_angle_deg: {max: 6.0}
  settling_time_s.r: {max: 6.0}
  final_abs_error.x: {max: 0.005}
