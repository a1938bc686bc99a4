"""The simulation layer: scenario schema, closed-loop runner, trajectory, metrics and recording
(above the plant and the controllers, below the pipeline)."""
