"""Estimation: the Kalman filter with its disturbance observer, target selection, and the prediction through the commands in flight."""
