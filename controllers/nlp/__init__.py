"""The NMPC's nonlinear programs: the OCP and its multiple-shooting transcription, SQP-RTI, IPOPT."""
