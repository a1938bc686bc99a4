"""The simulated world: parameters, MJCF plant, state layout, sensors, disturbances, runner, CLI."""
