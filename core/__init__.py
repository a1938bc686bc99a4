"""The core every layer stands on: state layout, parameters, rotations, schedules, data paths and
the interface types between the runner and a controller."""
