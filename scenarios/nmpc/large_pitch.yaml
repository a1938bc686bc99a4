name: nmpc_large_pitch
description: >
  Where the NMPC matters: the physical preset (its rotors' whole 0.2-3.8 N range as the band) starts
  pitched by 1 rad (57 deg). The linear MPC balances but swings the pendulum to ~27 deg and has not
  settled x after 10 s; the NMPC, whose model knows that a tilted rotor plane lifts less and that a
  lighter thrust lightens the pendulum (it feels g + z''), keeps it within ~10 deg and settles.
seed: 0
model: {preset: physical}
timing: {duration_s: 10.0}
x0: {beta: 1.0}
constraints: {r: 0.25, s: 0.25, beta: 0.5, gamma: 0.5, xdot: 4.0, ydot: 4.0, zdot: 4.0}
controller: {type: nmpc, horizon: 20, Q: 10.0, R: 0.1}
expect:
  status: ok
  peak_pendulum_angle_deg: {max: 11.03041}
  settling_time_s.x: {max: 6.063}
  final_abs_error.x: {max: 0.001117}
  controller.solve_failed.sum: {max: 0.0}
