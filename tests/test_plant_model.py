"""Truth plant, parameters and presets, state map, linear and nonlinear models (issue 2)."""

import math

import mujoco
import numpy as np
import pytest
import scipy.linalg

import quadpend.controllers.models.nonlinear as nlm
from quadpend.controllers.models.linear import controllability_rank, discretize, hover_model
from quadpend.core.layout import STATES
from quadpend.core.params import ParameterError, QuadParams, make_params
from quadpend.core.paths import model_xml
from quadpend.plant.linearize import MujocoDerivative, linearize_continuous, linearize_discrete
from quadpend.plant.mapping import StateMap
from quadpend.plant.model import compile_model
from quadpend.plant.plant import Plant

S = STATES.index


# ---- MJCF structure ------------------------------------------------------------------------
def test_every_element_is_named(physical):
    m = compile_model(physical)
    kinds = {
        "body": (m.nbody, mujoco.mjtObj.mjOBJ_BODY),
        "joint": (m.njnt, mujoco.mjtObj.mjOBJ_JOINT),
        "geom": (m.ngeom, mujoco.mjtObj.mjOBJ_GEOM),
        "site": (m.nsite, mujoco.mjtObj.mjOBJ_SITE),
        "actuator": (m.nu, mujoco.mjtObj.mjOBJ_ACTUATOR),
        "light": (m.nlight, mujoco.mjtObj.mjOBJ_LIGHT),
    }
    for kind, (count, obj) in kinds.items():
        for i in range(count):
            assert mujoco.mj_id2name(m, obj, i), f"{kind} {i} has no name"


def test_model_structure(physical):
    m = compile_model(physical)
    assert (m.nq, m.nv, m.nu, m.na) == (11, 9, 4, 0)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert m.opt.timestep == pytest.approx(0.002)
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    lag = compile_model(make_params("physical", motor_tau_s=0.015))
    assert lag.na == 4


def test_base_parameters_come_from_the_mjcf(physical):
    p = QuadParams.from_mjcf(str(model_xml()))
    assert p == physical
    assert p.vehicle_mass_kg == 0.5 and p.vehicle_inertia_kgm2 == (3.2e-3, 3.2e-3, 5.5e-3)
    assert p.arm_length_m == pytest.approx(0.17) and p.pendulum_length_m == pytest.approx(0.565)
    assert p.yaw_coefficient_m == pytest.approx(0.0169) and p.pendulum_mass_kg == pytest.approx(0.025)
    assert (p.thrust_min_N, p.thrust_max_N) == (0.2, 3.8)


def test_presets_reach_the_compiled_model(paper, physical):
    assert paper.yaw_coefficient_m == 1.0 and paper.pendulum_mass_kg <= 1e-6
    assert paper.input_lower_N == pytest.approx(-0.1) and paper.input_upper_N == pytest.approx(0.1)
    for p in (paper, physical):
        m = compile_model(p)
        assert m.body("pendulum").mass[0] == pytest.approx(p.pendulum_mass_kg)
        assert m.body("pendulum").ipos[2] == pytest.approx(p.pendulum_length_m)
        np.testing.assert_allclose(np.abs(m.actuator_gear[:, 5]), p.yaw_coefficient_m)
        np.testing.assert_allclose(m.actuator_ctrlrange, [[p.thrust_min_N, p.thrust_max_N]] * 4)
    # an override changes the model that is compiled
    heavy = make_params("physical", vehicle_mass_kg=0.7, arm_length_m=0.2)
    m = compile_model(heavy)
    assert m.body("vehicle").mass[0] == pytest.approx(0.7)
    assert np.linalg.norm(m.site("rotor_1_site").pos) == pytest.approx(0.2)


@pytest.mark.parametrize(
    "bad, field",
    [
        (dict(vehicle_mass_kg=-0.5), "vehicle_mass_kg"),
        (dict(pendulum_mass_kg=0.0), "pendulum_mass_kg"),
        (dict(pendulum_length_m=-1.0), "pendulum_length_m"),
        (dict(arm_length_m=0.0), "arm_length_m"),
        (dict(thrust_max_N=1.0), "cannot hold hover"),
        (dict(thrust_min_N=2.0), "cannot hold hover"),
        (dict(no_such_field=1.0), "no_such_field"),
    ],
)
def test_bad_parameters_name_the_field(bad, field):
    with pytest.raises(ParameterError, match=field):
        make_params("physical", **bad)


def test_unknown_preset_lists_the_known_ones():
    with pytest.raises(ParameterError, match="paper, physical"):
        make_params("papr")


# ---- trim and state map --------------------------------------------------------------------
@pytest.mark.parametrize("preset, extra", [("paper", {}), ("physical", {}), ("physical", {"motor_tau_s": 0.015})])
def test_hover_trim_holds_for_10_s(preset, extra):
    plant = Plant(make_params(preset, **extra))
    plant.reset(np.zeros(16))
    plant.step(5000)
    x = plant.state()
    assert plant.time_s == pytest.approx(10.0)
    drift = max(abs(x[S(n)]) for n in ("x", "y", "z"))
    assert drift < 1e-6, f"position drift {drift:.2e} m"
    assert np.abs(x).max() < 1e-6


def _random_states(rng, n):
    scale = STATES.vector(
        {
            "r": 0.2,
            "rdot": 1,
            "x": 1,
            "xdot": 2,
            "beta": 0.5,
            "betadot": 2,
            "s": 0.2,
            "sdot": 1,
            "y": 1,
            "ydot": 2,
            "gamma": 0.5,
            "gammadot": 2,
            "z": 1,
            "zdot": 1,
            "alpha": 2,
            "alphadot": 2,
        }
    )
    return rng.uniform(-1, 1, (n, 16)) * scale


def test_state_map_round_trips(physical, rng):
    m = compile_model(physical)
    smap = StateMap(m, physical.pendulum_length_m)
    for x in _random_states(rng, 200):
        qpos, qvel = smap.to_mujoco(x)
        x2 = smap.to_state(qpos, qvel)
        np.testing.assert_allclose(x2, x, rtol=0, atol=1e-12)
        qpos2, qvel2 = smap.to_mujoco(x2)  # MuJoCo -> 16 -> MuJoCo
        np.testing.assert_allclose(qpos2, qpos, rtol=0, atol=1e-12)
        np.testing.assert_allclose(qvel2, qvel, rtol=0, atol=1e-12)


def test_pendulum_twist_does_not_change_the_state(physical, rng):
    m = compile_model(physical)
    smap = StateMap(m, physical.pendulum_length_m)
    x = _random_states(rng, 1)[0]
    qpos, qvel = smap.to_mujoco(x)
    # twist the pendulum about its own rod (local z) and spin it about the rod
    q = qpos[7:11].copy()
    tw = np.array([math.cos(0.4), 0, 0, math.sin(0.4)])
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, q, tw)
    qpos[7:11] = out
    c, sn = math.cos(0.8), math.sin(0.8)  # the same angular velocity, seen in the twisted frame
    qvel[6:9] = np.array([[c, sn, 0], [-sn, c, 0], [0, 0, 1]]) @ qvel[6:9] + [0, 0, 3.0]
    np.testing.assert_allclose(smap.to_state(qpos, qvel), x, atol=1e-12)


def test_sign_convention_of_r_and_s(physical):
    """r is the pendulum's offset along +x, s along -y: both are L times its tilt about +y / +x."""
    plant = Plant(physical)
    plant.reset(STATES.vector({"r": 0.05, "s": 0.05}))
    m, d = plant.model, plant.data
    com = d.xipos[m.body("pendulum").id] - d.xpos[m.body("vehicle").id]
    assert com[0] == pytest.approx(0.05) and com[1] == pytest.approx(-0.05)
    # the pendulum axis is tilted positively about +y and +x, so s grows when left alone (s'' = g/L s)
    plant.set_thrust(np.full(4, physical.hover_thrust_N))
    plant.step(50)
    x = plant.state()
    assert x[S("r")] > 0.05 and x[S("s")] > 0.05 and x[S("rdot")] > 0 and x[S("sdot")] > 0


def test_state_velocities_agree_with_mujoco(physical, rng):
    """rdot, sdot and the Euler rates are the time derivatives of r, s and the angles."""
    md = MujocoDerivative(physical)
    for x in _random_states(rng, 20):
        th = np.full(4, physical.hover_thrust_N)
        xp = md.rollout(x, th, 1)  # one RK4 step of 2 ms
        # compare the finite difference with the mean of the rates at both ends
        fd = (xp - x) / md.model.opt.timestep
        for pos, vel in (
            ("r", "rdot"),
            ("s", "sdot"),
            ("beta", "betadot"),
            ("gamma", "gammadot"),
            ("alpha", "alphadot"),
        ):
            mean_rate = 0.5 * (x[S(vel)] + xp[S(vel)])
            assert fd[S(pos)] == pytest.approx(mean_rate, abs=2e-4 * (1 + abs(mean_rate))), pos
        d0 = md.derivative(x, th)
        assert d0[S("r")] == pytest.approx(x[S("rdot")], abs=1e-8)


# ---- linear models -------------------------------------------------------------------------
def test_analytic_model_matches_mujoco_paper_preset(paper):
    A, B = linearize_continuous(paper)
    lm = hover_model(paper, coupling=False)  # the paper's own model
    dA, dB = np.abs(A - lm.A).max(), np.abs(B - lm.B).max()
    assert dA <= 1e-4 and dB <= 1e-4, (dA, dB)


def test_analytic_model_matches_mujoco_with_mass_coupling(physical):
    A, B = linearize_continuous(physical)
    lm = hover_model(physical, coupling=True)
    assert np.abs(A - lm.A).max() <= 1e-4 and np.abs(B - lm.B).max() <= 1e-4
    # and the coupling is what makes it match: without it the model is visibly wrong
    un = hover_model(physical, coupling=False)
    assert np.abs(A - un.A).max() > 0.5


@pytest.mark.parametrize("preset", ["paper", "physical"])
def test_discrete_model_matches_mujoco_rollouts(preset):
    p = make_params(preset)
    Ad, Bd = linearize_discrete(p, 0.1)
    dm = discretize(hover_model(p), 0.1)
    assert np.abs(Ad - dm.A).max() <= 1e-5 and np.abs(Bd - dm.B).max() <= 1e-5


def test_discrete_model_is_controllable(paper):
    dm = discretize(hover_model(paper), 0.1)
    assert dm.dt_s == 0.1
    assert controllability_rank(dm) == 16


def test_dare_minimum_eigenvalue(paper):
    """Paper: min eig(P) = 10.01 for Q = 10 I, R = 0.1 I. Since P = Q + K'RK + A_K'PA_K >= Q, the
    minimum is >= 10 exactly; our model gives 10.00008 (the excess comes from the weakly coupled
    yaw/altitude directions). We pin 10.0 to 1e-3; the paper's extra 0.01 is below its printed
    precision of the model and not reproducible from the stated parameters."""
    dm = discretize(hover_model(paper, coupling=False), 0.1)
    P = scipy.linalg.solve_discrete_are(dm.A, dm.B, 10 * np.eye(16), 0.1 * np.eye(4))
    ev = np.linalg.eigvalsh(P)
    assert 10.0 - 1e-9 <= ev.min() <= 10.001
    assert ev.max() == pytest.approx(4.93e4, rel=0.01)


# ---- nonlinear reference model -------------------------------------------------------------
@pytest.mark.parametrize("preset", ["paper", "physical"])
def test_nonlinear_model_matches_mujoco_accelerations(preset, rng):
    p = make_params(preset)
    md = MujocoDerivative(p)
    worst_pend = worst_all = 0.0
    for x in _random_states(rng, 120):
        th = p.hover_thrust_N + rng.uniform(-0.1, 0.1, 4)
        f_mj = md.derivative(x, th)
        # Hehn's pendulum equations driven by MuJoCo's own base acceleration
        a = f_mj[STATES.indices(["xdot", "ydot", "zdot"])]
        rdd, dydd = nlm.pendulum_accelerations(
            x[S("r")], -x[S("s")], x[S("rdot")], -x[S("sdot")], a, p.pendulum_length_m, p.g_mps2
        )
        ref = f_mj[STATES.indices(["rdot", "sdot"])]
        worst_pend = max(worst_pend, np.max(np.abs(np.array([rdd, -dydd]) - ref) / np.maximum(np.abs(ref), 1e-3)))
        f_np = nlm.derivative(p, x, th)
        worst_all = max(worst_all, np.max(np.abs(f_np - f_mj) / np.maximum(np.abs(f_mj), 1e-3)))
    assert worst_pend <= 1e-3 and worst_all <= 1e-3, (worst_pend, worst_all)


def test_nonlinear_model_linearises_to_the_hover_model(physical):
    A, B = nlm.linearize(physical, np.zeros(16), np.full(4, physical.hover_thrust_N))
    lm = hover_model(physical)
    assert np.abs(A - lm.A).max() < 1e-6 and np.abs(B - lm.B).max() < 1e-6


def test_wind_force_enters_pendulum_with_opposite_sign(physical):
    """A force F on the vehicle gives +F/M on x'' and -F/M on r'' (the pendulum feels the base)."""
    md = MujocoDerivative(physical)
    th = np.full(4, physical.hover_thrust_N)
    F = 0.05
    f = md.derivative(np.zeros(16), th, force_W=np.array([F, F, 0.0]))
    M = physical.vehicle_mass_kg
    assert f[S("xdot")] == pytest.approx(F / M, rel=0.06) and f[S("rdot")] == pytest.approx(-F / M, rel=0.06)
    # s = -dy, so a +y force pushes s positive
    assert f[S("ydot")] == pytest.approx(F / M, rel=0.06) and f[S("sdot")] == pytest.approx(F / M, rel=0.06)
    np.testing.assert_allclose(nlm.derivative(physical, np.zeros(16), th, force_W=[F, F, 0.0]), f, atol=1e-6)


def test_batch_state_map_matches_single(physical, rng):
    from quadpend.plant.mapping import states_from_mujoco

    smap = StateMap(compile_model(physical), physical.pendulum_length_m)
    X = _random_states(rng, 50)
    Q, V = zip(*(smap.to_mujoco(x) for x in X))
    np.testing.assert_allclose(states_from_mujoco(smap, np.array(Q), np.array(V)), X, atol=1e-12)


def test_the_per_period_state_and_tilt_are_one_formula(physical, rng):
    """The runner's per-period path (plain floats: the state and the tilt in one pass), ``to_state``
    and ``cos_tilt`` agree bit for bit; the batch path over a trajectory is the same formula on
    numpy's columns (its trigonometry may differ from ``math``'s in the last bit)."""
    from quadpend.plant.mapping import pendulum_cos_tilt, states_from_mujoco

    smap = StateMap(compile_model(physical), physical.pendulum_length_m)
    Q, V = map(np.array, zip(*(smap.to_mujoco(x) for x in _random_states(rng, 50))))
    Q[:, smap.q_quat_WB] *= 1.0 + 1e-3 * rng.standard_normal((50, 1))  # not normalised: both normalise
    X, C = states_from_mujoco(smap, Q, V), pendulum_cos_tilt(smap, Q)
    for q, v, x, c in zip(Q, V, X, C):
        vals, cos_tilt = smap.state_and_cos_tilt(q.tolist(), v.tolist())
        assert cos_tilt == smap.cos_tilt(q) and smap.to_state(q, v).tolist() == vals
        np.testing.assert_allclose(vals, x, rtol=0, atol=1e-15)
        assert abs(cos_tilt - c) <= 1e-15


def test_a_zero_quaternion_maps_to_nan_not_an_exception(physical):
    smap = StateMap(compile_model(physical), physical.pendulum_length_m)
    q, v = smap.to_mujoco(np.zeros(16))
    q[smap.q_quat_WB] = 0.0
    assert np.isnan(smap.to_state(q, v)[STATES.index("alpha")]) and np.isnan(smap.cos_tilt(q))
    assert np.isnan(states_from_mujoco_one(smap, q, v)[STATES.index("alpha")])


def states_from_mujoco_one(smap, q, v):
    from quadpend.plant.mapping import states_from_mujoco

    with np.errstate(invalid="ignore", divide="ignore"):
        return states_from_mujoco(smap, q[None], v[None])[0]


# ---- the pendulum's pivot above the centre of mass (the real rig: ~5 cm) --------------------------
@pytest.mark.parametrize("preset", ["paper", "physical"])
@pytest.mark.parametrize("offset_m", [0.05, -0.03, 0.2])
def test_analytic_model_with_pivot_offset_matches_mujoco(preset, offset_m):
    """The MJCF moves the ball joint ``pivot_offset_m`` up the body z axis; the analytic model (four
    equations per plane) follows it to 1e-5, while the model without the offset is visibly wrong."""
    p = make_params(preset, pivot_offset_m=offset_m)
    assert compile_model(p).body("pendulum").pos[2] == pytest.approx(offset_m)
    A, B = linearize_continuous(p)
    lm = hover_model(p)
    assert np.abs(A - lm.A).max() <= 1e-5 and np.abs(B - lm.B).max() <= 1e-5
    flat = hover_model(p.replace(pivot_offset_m=0.0))
    assert np.abs(B - flat.B).max() > 0.1  # the offset couples the torques into r'' and x''


def test_rotor_thrust_gain_scales_force_and_yaw_torque(physical):
    """A rotor with gain k makes k newtons of thrust (and k times its yaw reaction) per newton commanded."""
    k = (1.0, 0.7, 1.0, 1.3)
    m = compile_model(physical.replace(rotor_thrust_gain=k))
    for i in range(4):
        g = m.actuator(f"thrust_{i + 1}").gear
        assert g[2] == pytest.approx(k[i]) and abs(g[5]) == pytest.approx(k[i] * physical.yaw_coefficient_m)
