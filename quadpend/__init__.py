"""quadpend: a MuJoCo physics-in-the-loop testbed for a quadrotor balancing an inverted pendulum."""
