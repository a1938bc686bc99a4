name: nmpc
description: >
  The nonlinear MPC (SQP-RTI) beside the regulation MPC it extends, on the paper_controllers
  scorecard's plant, start and perturbations (the same base and axes): vehicle mass +-30 %, pendulum
  length +-20 % (both design on the nominal plant), rotor 1 at 70-100 % effectiveness, 0-2 control
  periods of latency, Dryden turbulence from light to severe. 20 seeds per cell.
# The physical preset (0.2-3.8 N per rotor): on the paper's +-0.1 N band about the 1.29 N hover
# thrust, a rotor at 90 % (-0.13 N) or a 30 % mass error (+-0.39 N per rotor) cannot be held by any
# controller (measured: every controller falls at every non-nominal mass, rotor and latency-2 level),
# so those axes would read 0 % for everyone. The paper's weights (Q = 10 I, R = 0.1 I) and horizon
# (N = 20) are kept.
base:
  model: {preset: physical}
  timing: {duration_s: 10.0, ctrl_dt_s: 0.1}
  x0: {beta: 0.1, s: 0.05, y: 0.12, z: 0.1, alpha: 0.12, r: 0.01, x: 0.2}   # the paper's start state
  constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
  metrics: {settling_fraction: 0.05, settling_floor: 0.01}   # 1 cm / 0.01 rad: above the noise-driven wander
  # everyday motion capture on every channel (0.2 mm, 0.4 mrad, as fig11_output_mpc_realistic_noise),
  # rates 2 mm/s and 1 mrad/s
  sensors:
    channels: full_state
    noise_std: {r: 2.0e-4, s: 2.0e-4, x: 2.0e-4, y: 2.0e-4, z: 2.0e-4, alpha: 4.0e-4, beta: 4.0e-4,
                gamma: 4.0e-4, rdot: 2.0e-3, sdot: 2.0e-3, xdot: 2.0e-3, ydot: 2.0e-3, zdot: 2.0e-3,
                alphadot: 1.0e-3, betadot: 1.0e-3, gammadot: 1.0e-3}
controllers:
  mpc: {controller: {type: mpc, horizon: 20, Q: 10.0, R: 0.1}}
  nmpc: {controller: {type: nmpc, horizon: 20, Q: 10.0, R: 0.1}}
seeds: 20
x0_jitter: {r: 0.01, s: 0.01, x: 0.05, y: 0.05}
axes:
  mass:
    description: vehicle mass on the plant (factor); the controllers design on the nominal mass
    path: model.plant_scale.vehicle_mass_kg
    levels: {"x0.7": 0.7, "x0.85": 0.85, "x1": null, "x1.15": 1.15, "x1.3": 1.3}   # null: the base's value
    nominal: "x1"
  pendulum_length:
    description: pendulum length on the plant (factor)
    path: model.plant_scale.pendulum_length_m
    levels: {"x0.8": 0.8, "x0.9": 0.9, "x1": null, "x1.1": 1.1, "x1.2": 1.2}
    nominal: "x1"
  rotor_1:
    description: rotor 1 keeps this fraction of its thrust from t = 0
    levels:
      "100%": {faults: []}
      "90%": {faults: [{type: rotor_loss, rotor: 1, effectiveness: 0.9, at_s: 0.0}]}
      "80%": {faults: [{type: rotor_loss, rotor: 1, effectiveness: 0.8, at_s: 0.0}]}
      "70%": {faults: [{type: rotor_loss, rotor: 1, effectiveness: 0.7, at_s: 0.0}]}
    nominal: "100%"
  latency:
    description: command latency in control periods (0.1 s); every design predicts through it
    path: timing.latency_steps
    levels: {"0": 0, "1 step": 1, "2 steps": 2}
    nominal: "0"
  turbulence:
    description: Dryden (MIL-HDBK-1797) at 3 m, convected by a 5 m/s mean wind (about 0.23 N of steady drag)
    levels:
      none: {disturbances: []}
      light: {disturbances: [{type: dryden, severity: light}]}
      moderate: {disturbances: [{type: dryden, severity: moderate}]}
      severe: {disturbances: [{type: dryden, severity: severe}]}
    nominal: none
# balanced for the whole run and back within 0.25 m of the hover point at the end
success:
  status: ok
  final_abs_error.x: {max: 0.25}
  final_abs_error.y: {max: 0.25}
  final_abs_error.z: {max: 0.25}
