# mylab/ctrl.py -- anywhere on your PYTHONPATH, or in an installed package
from typing import ClassVar

import numpy as np
import scipy.linalg

import quadpend


class UserLQRConfig(quadpend.ControllerConfig):  # strict: a misspelt YAML key is an error
    q: float = 10.0
    r: float = 0.1


@quadpend.register("user_lqr", config=UserLQRConfig)
class UserLQR:
    diagnostics: ClassVar = {"effort_N": quadpend.Diagnostic("N", description="sum of |thrust deviations|")}

    def __init__(self, config: UserLQRConfig, context: quadpend.DesignContext):
        m = context.discrete_model()  # the hover model, ZOH at the scenario's control period
        Q, R = config.q * np.eye(m.n), config.r * np.eye(m.m)
        P = scipy.linalg.solve_discrete_are(m.A, m.B, Q, R)
        self.K = np.linalg.solve(R + m.B.T @ P @ m.B, m.B.T @ P @ m.A)
        self.idx = [context.channels.index(n) for n in quadpend.STATES.names]

    def reset(self):
        pass

    def step(self, meas, ref):
        x = meas.y[self.idx]  # measured channels -> the 16 states, by name
        u = -self.K @ (x - ref.x_ref)  # rotor-thrust deviations from hover, N
        return quadpend.Command(u, {"effort_N": float(np.abs(u).sum())}, x_hat=x)
