# yaml-language-server: $schema=../schemas/bench.schema.json
name: v1
version: 1
description: >
  quadpend's first bench suite: the paper's situations (regulation inside and outside X_f, output
  feedback under wind, the adaptive circle) and what a real rig adds (the physical preset's rotor
  range, a combined translation and turn, large tilts, the rig's fast small circle with lag and
  latency, model errors, a weak rotor, turbulence), each on seeded cells with a success criterion; and the
  controller's own step time against the LQR's.
# the reference tuning of each shipped controller (tasks and cells may override): the paper's
# weights Q = 10 I, R = 0.1 I and horizon N = 20
designs:
  lqr: {type: lqr, Q: 10.0, R: 0.1}
  saturated_lqr: {type: saturated_lqr, Q: 10.0, R: 0.1, saturation: clip}
  mpc: {type: mpc, horizon: 20, Q: 10.0, R: 0.1}
  # output feedback tuned for everyday motion capture (0.2 mm, 0.4 mrad), as the everyday sensors below
  output_mpc: {scenario: paper/fig11_output_mpc_realistic_noise}
  adaptive_mpc: {scenario: paper/fig14_adaptive_circle}
  # the nonlinear MPC (the [nmpc] extra): the linear MPC's weights and horizon, SQP-RTI
  nmpc: {type: nmpc, horizon: 20, Q: 10.0, R: 0.1}

tasks:
  regulation:
    description: >
      Back to hover from the paper's start state (r = 0.01 m, s = 0.05 m, x = 0.2 m, y = 0.12 m,
      z = 0.1 m, alpha = 0.12 rad, beta = 0.1 rad) and seeded starts around it, with everyday
      motion capture on every state; on the paper's +-0.1 N band and on the physical preset
      (0.2-3.8 N per rotor).
    base: paper/fig4_mpc_outside_xf
    set:
      timing.duration_s: 12.0
      metrics: {settling_fraction: 0.05, settling_floor: 0.01}
      sensors:
        channels: full_state
        noise_std: {r: 2.0e-4, s: 2.0e-4, x: 2.0e-4, y: 2.0e-4, z: 2.0e-4, alpha: 4.0e-4, beta: 4.0e-4,
                    gamma: 4.0e-4, rdot: 2.0e-3, sdot: 2.0e-3, xdot: 2.0e-3, ydot: 2.0e-3, zdot: 2.0e-3,
                    alphadot: 1.0e-3, betadot: 1.0e-3, gammadot: 1.0e-3}
    seeds: 20
    x0_jitter: {r: 0.01, s: 0.01, x: 0.05, y: 0.05}
    cells:
      paper_start: {description: "the paper's start state, paper band (noise seeds only)", x0_jitter: {}}
      paper_band: {description: "seeded starts around it, paper band"}
      physical: {description: "seeded starts around it, physical preset", set: {model.preset: physical}}
    success:
      final_abs_error.x: {max: 0.02}
      final_abs_error.y: {max: 0.02}
      final_abs_error.z: {max: 0.02}
    metrics:
      settling_time_s.x: lower
      peak_pendulum_angle_deg: lower
      rms_tracking_error_m: lower

  outside_xf:
    description: >
      The Fig 4 situation: from starts outside the terminal set X_f, where the LQR input -K x0
      leaves the paper's +-0.1 N band (the plant clips every command to the band, so what counts is
      balancing from there without breaking a state constraint); exact measurements, as in the paper.
    base: paper/fig4_mpc_outside_xf
    seeds: 20
    x0_jitter: {r: 0.01, s: 0.01, x: 0.05, y: 0.05}
    cells:
      paper_start: {description: "the paper's start state", seeds: 1, x0_jitter: {}}
      jittered: {description: seeded starts around it}
      farther: {description: "1.5 x the paper's start state, seeded around it",
                set: {x0: {beta: 0.15, s: 0.075, y: 0.18, z: 0.15, alpha: 0.18, r: 0.015, x: 0.3}}}
    success:
      max_constraint_violation: {max: 0.0}
      final_abs_error.x: {max: 0.01}
    metrics:
      settling_time_s.x: lower
      peak_pendulum_angle_deg: lower

  output_feedback:
    description: >
      The Fig 11 setpoint step (x to 1 m at 5 s) under 0.1 N of wind in [1, 2] s and [10, 15] s, with
      the scenario's partial, noisy sensors (positions, attitude, pendulum, pitch and roll rates):
      lab-grade and everyday motion capture. A state-feedback controller cannot take it.
    base: paper/fig11_output_mpc
    seeds: 10
    cells:
      lab_mocap: {description: "20 um, 0.04 mrad", designs: {output_mpc: {scenario: paper/fig11_output_mpc}}}
      everyday_mocap: {description: "0.2 mm, 0.4 mrad", base: paper/fig11_output_mpc_realistic_noise}
    success:
      final_abs_error.x: {max: 0.01}
      final_abs_error.y: {max: 0.01}
    metrics:
      wind_windows.1.peak_error_m: lower
      steps.0.settling_time_s.x: lower
      rms_tracking_error_m: lower

  combined_command:
    description: >
      A 1 m translation on x with a 2.5 rad yaw turn, commanded together at 1 s from hover, with
      everyday motion capture on every state; paper band and physical preset.
    base: paper/fig4_mpc_outside_xf
    set:
      x0: {}
      timing.duration_s: 12.0
      references.setpoints: [{at_s: 1.0, x: 1.0, alpha: 2.5}]
      sensors:
        channels: full_state
        noise_std: {r: 2.0e-4, s: 2.0e-4, x: 2.0e-4, y: 2.0e-4, z: 2.0e-4, alpha: 4.0e-4, beta: 4.0e-4,
                    gamma: 4.0e-4, rdot: 2.0e-3, sdot: 2.0e-3, xdot: 2.0e-3, ydot: 2.0e-3, zdot: 2.0e-3,
                    alphadot: 1.0e-3, betadot: 1.0e-3, gammadot: 1.0e-3}
    seeds: 20
    cells:
      paper_band: {}
      physical: {set: {model.preset: physical}}
    success:
      final_abs_error.x: {max: 0.02}
      final_abs_error.y: {max: 0.02}
      steps.0.settling_time_s.alpha: {max: 8.0}
    metrics:
      steps.0.settling_time_s.x: lower
      steps.0.settling_time_s.alpha: lower
      peak_pendulum_angle_deg: lower

  large_tilt:
    description: >
      Where linearisation costs: starts tilted by about 1 rad (57 deg) on the physical preset (its
      rotors' whole 0.2-3.8 N range), exact measurements; balanced with the pendulum within 20 deg
      and back at the hover point. A model that knows that a tilted rotor plane lifts less, and
      that the pendulum feels g + z'', keeps the swing small.
    base: paper/fig4_mpc_outside_xf   # as scenarios/nmpc/large_pitch (whose own controller needs casadi)
    set: {model.preset: physical, x0: {beta: 1.0}, timing.duration_s: 10.0}
    seeds: 10
    x0_jitter: {beta: 0.1, gamma: 0.1}
    cells:
      pitch: {description: "pitched by 1 rad"}
      pitch_and_roll: {description: "pitched and rolled by 0.8 rad", set: {x0: {beta: 0.8, gamma: 0.8}}}
    success:
      peak_pendulum_angle_deg: {max: 20.0}
      final_abs_error.x: {max: 0.05}
      final_abs_error.y: {max: 0.05}
    metrics:
      peak_pendulum_angle_deg: lower
      settling_time_s.x: lower

  circles:
    description: >
      Circles with the pendulum leaning out: the Fig 14 ramp (R = 2 m, Omega 0.5 -> 1.2 rad/s at
      10 Hz), and the real rig's circle (R = 0.1 m at Omega = sqrt(g/L) = 4.17 rad/s, 50 Hz, 15 ms
      motor lag, one step of latency, physical preset). Starts on the circle, pendulum pushed out.
    base: paper/fig14_adaptive_circle
    seeds: 10
    x0_jitter: {r: 0.01, s: 0.01}
    cells:
      fig14_ramp: {description: "R = 2 m, Omega ramp 0.5 -> 1.2 rad/s, 10 Hz"}
      rig:
        description: "R = 0.1 m, Omega = 4.17 rad/s, 50 Hz, 15 ms lag, 1 step latency"
        base: circle_physical_rig
        set:
          timing.duration_s: 10.0
          references.circle: {radius_m: 0.1, omega_radps: 4.17, altitude_m: 1.0, start_on_circle: true}
        designs: {adaptive_mpc: {scenario: circle_physical_rig}}
    success:
      rms_tracking_error_m: {max: 0.1}
    metrics:
      rms_tracking_error_m: lower
      peak_pendulum_angle_deg: lower

  robustness:
    description: >
      The robustness scorecard's axes on the physical preset, one at a time, from the paper's start
      state with everyday motion capture: vehicle mass and pendulum length off by 15 % and 10 % (the
      designs use the nominal plant), rotor 1 at 90 %, one control period of latency, light
      Dryden turbulence.
    base: paper/fig4_mpc_outside_xf
    set:
      model.preset: physical
      timing.duration_s: 10.0
      metrics: {settling_fraction: 0.05, settling_floor: 0.01}
      sensors:
        channels: full_state
        noise_std: {r: 2.0e-4, s: 2.0e-4, x: 2.0e-4, y: 2.0e-4, z: 2.0e-4, alpha: 4.0e-4, beta: 4.0e-4,
                    gamma: 4.0e-4, rdot: 2.0e-3, sdot: 2.0e-3, xdot: 2.0e-3, ydot: 2.0e-3, zdot: 2.0e-3,
                    alphadot: 1.0e-3, betadot: 1.0e-3, gammadot: 1.0e-3}
    seeds: 20
    x0_jitter: {r: 0.01, s: 0.01, x: 0.05, y: 0.05}
    cells:
      nominal: {}
      mass_x0.85: {set: {model.plant_scale.vehicle_mass_kg: 0.85}}
      mass_x1.15: {set: {model.plant_scale.vehicle_mass_kg: 1.15}}
      length_x0.9: {set: {model.plant_scale.pendulum_length_m: 0.9}}
      length_x1.1: {set: {model.plant_scale.pendulum_length_m: 1.1}}
      rotor1_90: {set: {faults: [{type: rotor_loss, rotor: 1, effectiveness: 0.9, at_s: 0.0}]}}
      latency_1: {set: {timing.latency_steps: 1}}
      turbulence: {set: {disturbances: [{type: dryden, severity: light}]}}
    success:
      final_abs_error.x: {max: 0.25}
      final_abs_error.y: {max: 0.25}
      final_abs_error.z: {max: 0.25}
    metrics:
      peak_pendulum_angle_deg: lower
      rms_tracking_error_m: lower

# the controller's own step time: on the first of these cells whose task the target takes
compute:
  cells: [regulation.paper_start, circles.rig]
  repeats: 3
  quick_repeats: 1
