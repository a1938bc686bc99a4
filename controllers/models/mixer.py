"""The mixer: from a collective thrust and body torques to the four rotor thrusts, and back.

Rotors 1 and 2 sit on the +x and -x arm (the pitch pair), 3 and 4 on the -y and +y arm (the roll
pair), each pushing along body +z at the arm's tip and twisting the body by ``-kappa`` (rotors 1, 2)
or ``+kappa`` (3, 4) newton-metres per newton (the MJCF's actuator gears)::

    T     = f1 + f2 + f3 + f4                 collective thrust, N
    tau_x = l (f4 - f3)                       roll torque about body x, N*m
    tau_y = l (f2 - f1)                       pitch torque about body y, N*m
    tau_z = kappa (-f1 - f2 + f3 + f4)        yaw torque about body z, N*m

A hand-written policy (a PD on attitude, say) computes ``T`` and ``tau`` and asks :func:`mix` for the
thrusts; ``tests/test_mixer.py`` checks the matrix against the generalised forces MuJoCo applies.
"""

from __future__ import annotations

import numpy as np

from quadpend.core.params import QuadParams


def mixer_matrix(params: QuadParams) -> np.ndarray:
    """(4, 4) ``M`` with ``[T, tau_x, tau_y, tau_z] = M @ [f1, f2, f3, f4]`` (N, N*m; body frame)."""
    l, k = params.arm_length_m, params.yaw_coefficient_m
    return np.array([[1.0, 1.0, 1.0, 1.0], [0.0, 0.0, -l, l], [-l, l, 0.0, 0.0], [-k, -k, k, k]])


def mix(collective_N: float, torque_B_Nm, params: QuadParams) -> np.ndarray:
    """The rotor thrusts (4,) N, rotors 1..4, that make the collective thrust ``collective_N`` (N) and
    the body torques ``torque_B_Nm`` (3,) (roll, pitch, yaw; N*m, body frame). Thrusts outside the
    rotors' range are returned as they are: clip them, or subtract ``params.hover_thrust_N`` for the
    deviations a quadpend action (``step_newtons``) takes."""
    rhs = np.concatenate([[float(collective_N)], np.asarray(torque_B_Nm, float).reshape(3)])
    return np.linalg.solve(mixer_matrix(params), rhs)


def unmix(thrust_N, params: QuadParams) -> tuple[float, np.ndarray]:
    """(collective thrust N, body torques (3,) N*m) of the rotor thrusts ``thrust_N`` (4,) N."""
    w = mixer_matrix(params) @ np.asarray(thrust_N, float).reshape(4)
    return float(w[0]), w[1:]
