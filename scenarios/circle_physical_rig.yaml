name: circle_physical_rig
description: >
  Adaptive MPC on the physical preset as the real rig runs it (50 Hz commands, one period = 20 ms of
  latency, 15 ms motor lag, hardware band 0.2-3.8 N per rotor): a 1 m circle at 1 m altitude while
  Omega ramps from 1 rad/s to the pendulum's natural rate 4.17 rad/s (2-18 s); the pendulum leans
  from 4 to 46 deg. Starts on the circle with the pendulum pushed 2 cm outwards.
seed: 0
model: {preset: physical, overrides: {motor_tau_s: 0.015}}
timing: {duration_s: 20.0, ctrl_dt_s: 0.02, latency_steps: 1}
x0: {r: 0.02}          # offset from the nominal circle, in frame C
references:
  circle:
    radius_m: 1.0
    omega_radps: {ramp: {start: 1.0, end: 4.17, t0_s: 2.0, t1_s: 18.0}}
    altitude_m: 1.0
    start_on_circle: true
controller:
  type: adaptive_mpc     # defaults: terminal_cost dare, horizon 20 (0.4 s), motor-lag model, latency predicted
  Q: 15.0
  R: 0.8
  quantum_omega_radps: 0.02   # 160 designs over the ramp
expect:
  status: ok
  peak_pendulum_angle_deg: {max: 52.202499}
  controller.radial_error_m.rms: {max: 0.047754}
  controller.altitude_error_m.rms: {max: 0.028731}
  controller.qp_failed.sum: {max: 0.0}
