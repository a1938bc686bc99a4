name: fig14_adaptive_circle
description: >
  Figs 14-15, adaptive MPC on a circle of radius 2 m at 1 m altitude while Omega ramps from 0.5 to
  1.2 rad/s (5-35 s); starts on the circle with the pendulum pushed 3 cm out of its nominal lean.
seed: 0
model: {preset: paper}
timing: {duration_s: 40.0}
x0: {r: 0.03}          # offset from the nominal circle, in frame C
references:
  circle:
    radius_m: 2.0
    omega_radps: {ramp: {start: 0.5, end: 1.2, t0_s: 5.0, t1_s: 35.0}}
    altitude_m: 1.0
    start_on_circle: true
controller:
  type: adaptive_mpc
  horizon: 20
  Q: 15.0
  R: 0.8
  terminal_cost: 20.0   # the paper's P = 20 I, kept explicit: the default is now dare (needed at 50/100 Hz)
expect:
  status: ok
  peak_pendulum_angle_deg: {max: 17.546331}
  controller.radial_error_m.rms: {max: 0.049813}
  controller.altitude_error_m.rms: {max: 0.008635}
  controller.qp_failed.sum: {max: 0.0}
