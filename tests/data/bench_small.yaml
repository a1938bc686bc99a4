# A small suite for the tests of `quadpend bench`: the shapes of bench/v1 (a regulation task with
# seeded starts and noise, a task state feedback cannot take), with enough seeds for compare's tests
name: small
version: 1
description: test suite
designs:
  lqr: {type: lqr, Q: 10.0, R: 0.1}
tasks:
  regulation:
    description: back to hover from seeded starts, everyday motion capture on every state
    base: paper/fig5_mpc_inside_xf
    set:
      timing.duration_s: 8.0
      sensors:
        channels: full_state
        noise_std: {r: 2.0e-4, s: 2.0e-4, x: 2.0e-4, y: 2.0e-4, z: 2.0e-4, alpha: 4.0e-4, beta: 4.0e-4,
                    gamma: 4.0e-4, rdot: 2.0e-3, sdot: 2.0e-3, xdot: 2.0e-3, ydot: 2.0e-3, zdot: 2.0e-3,
                    alphadot: 1.0e-3, betadot: 1.0e-3, gammadot: 1.0e-3}
    seeds: 12
    quick_seeds: 3
    x0_jitter: {r: 0.01, s: 0.01, x: 0.05, y: 0.05}
    cells:
      paper: {description: paper band}
    success:
      final_abs_error.x: {max: 0.05}
    metrics:
      peak_pendulum_angle_deg: lower
      rms_tracking_error_m: lower
  partial_sensors:
    description: the Fig 11 sensors (no rates), 2 s
    base: paper/fig11_output_mpc
    set: {timing.duration_s: 2.0}
    seeds: 2
    cells:
      lab: {}
  circle:
    description: the real rig's fast small circle at 50 Hz, 2 s (where BLAS threading once showed)
    base: circle_physical_rig
    set:
      timing.duration_s: 2.0
      references.circle: {radius_m: 0.1, omega_radps: 4.17, altitude_m: 1.0, start_on_circle: true}
    seeds: 2
    cells:
      rig: {}
    success:
      rms_tracking_error_m: {max: 0.5}
    metrics:
      rms_tracking_error_m: lower
compute:
  cells: [regulation.paper]
  repeats: 1
