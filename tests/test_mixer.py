"""The public mixer against what MuJoCo applies: the generalised force of the vehicle's free joint
from the four thrust actuators is the collective thrust along body z and the body torques asked for."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import quadpend
from quadpend.controllers.models.mixer import mix, mixer_matrix, unmix
from quadpend.core.params import make_params
from quadpend.plant.plant import Plant


def _R_WB(alpha: float, beta: float, gamma: float) -> np.ndarray:
    """Rz(alpha) Ry(beta) Rx(gamma), written out here (not the code's own rotation)."""
    ca, sa, cb, sb, cg, sg = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta), np.cos(gamma), np.sin(gamma)
    Rz = np.array([[ca, -sa, 0], [sa, ca, 0], [0, 0, 1]])
    Ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    Rx = np.array([[1, 0, 0], [0, cg, -sg], [0, sg, cg]])
    return Rz @ Ry @ Rx


@pytest.mark.parametrize("preset", ["paper", "physical"])
@pytest.mark.parametrize("attitude", [(0.0, 0.0, 0.0), (0.7, 0.2, -0.3)])
def test_mix_makes_the_thrust_and_torques_mujoco_applies(preset, attitude):
    params = make_params(preset)
    plant = Plant(params)
    alpha, beta, gamma = attitude
    x = np.zeros(16)
    x[quadpend.STATES.index("alpha")], x[quadpend.STATES.index("beta")] = alpha, beta
    x[quadpend.STATES.index("gamma")] = gamma
    T, tau = 4 * params.hover_thrust_N, np.array([0.02, -0.03, 0.004])
    f = mix(T, tau, params)
    plant.reset(x, f)
    m, d = plant.model, plant.data
    mujoco.mj_forward(m, d)
    dof = m.jnt_dofadr[m.joint("vehicle_free").id]
    force_W = d.qfrc_actuator[dof : dof + 3]  # the free joint's translational dofs: world frame
    torque_B = d.qfrc_actuator[dof + 3 : dof + 6]  # rotational dofs: body frame
    R_WB = _R_WB(alpha, beta, gamma)
    np.testing.assert_allclose(force_W, R_WB @ [0.0, 0.0, T], atol=1e-12)
    np.testing.assert_allclose(torque_B, tau, atol=1e-12)


def test_unmix_inverts_mix_and_the_matrix_is_the_papers_geometry():
    p = make_params("paper")
    f = np.array([1.2, 1.3, 1.25, 1.35])
    T, tau = unmix(f, p)
    np.testing.assert_allclose(mix(T, tau, p), f, atol=1e-12)
    M = mixer_matrix(p)
    # pitch: rotor 2 (on -x) above rotor 1 pitches nose up (+tau_y); roll: rotor 4 (on +y) above 3 gives +tau_x
    assert M[2] @ [0, 1, 0, 0] > 0 and M[1] @ [0, 0, 0, 1] > 0 and M[3] @ [0, 0, 1, 0] > 0
    assert quadpend.mix is mix
