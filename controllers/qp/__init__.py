"""The QP layer: the condensed and sparse (OSQP) prediction QPs, their backends, and test problems."""
