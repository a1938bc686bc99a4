"""Models the controllers design on: the hover and circle linear models, the nonlinear model, actuation (latency, motor lag), yaw frames, the disturbance model."""
