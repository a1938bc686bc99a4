"""The applications on top of the pipeline: the CLI, sweeps, the paper report, stability analysis
and the measured operating envelope."""
