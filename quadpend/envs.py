"""Gymnasium environments of the quadpend plant, on the same code path as ``quadpend run``.

One ``step`` is one control period of the scenario: the action goes through the scenario's latency
queue and thrust band, is held over the physics steps with the disturbances evaluated per physics
step, and the observation is what the scenario's sensors measure (noise, bias, dropout) -- the
:class:`~quadpend.sim.runner.Episode` that :func:`quadpend.simulate` steps too.

    import gymnasium as gym, quadpend.envs
    env = gym.make("quadpend/Balance-v0")                  # or QuadpendEnv("lqr_hover", ...)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

Spaces and signals:
    observation: (n_channels,) float64, the scenario's ``sensors.channels`` as measured, SI units (m,
        m/s, rad, rad/s; names in ``env.unwrapped.channels``).
    action: (4,) in [-1, 1], rotor-thrust deviations scaled over the scenario's band:
        ``u_N = lower + (a + 1) / 2 * (upper - lower)`` (-1: lower bound, +1: upper; 0 is hover only
        for a symmetric band); clipped to [-1, 1].
    reward: ``alive - (e' Q e + u' R u) * ctrl_dt_s`` with ``e = x_true - x_ref`` (16 states, yaw
        wrapped) after the step and ``u`` the applied deviation (N); ``Q``, ``R`` diagonal, from
        ``reward_weights={"Q": ..., "R": ..., "alive": ...}`` (scalars or {name: weight}; default
        Q = I, R = 0.1 I, alive = 0: a pure cost; a positive ``alive`` per step keeps a learner from
        preferring an early fall to a long balance).
    terminated: the pendulum fell or the run diverged; truncated: the scenario's duration is over.
    info: ``x_true`` (16,), ``x_ref`` (16,) the reference at the observation's instant, ``t_s``,
        ``u_applied_N`` (4,), ``valid`` (n_channels,) dropout flags, ``channels``, ``status``, ``message``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping

import gymnasium as gym
import numpy as np

from quadpend.controllers.design import weight_matrix
from quadpend.core.interface import Command, Measurement, ReferenceSample
from quadpend.core.layout import INPUTS, STATES
from quadpend.pipeline import Result, load_scenario, metrics_document
from quadpend.sim.metrics import state_error
from quadpend.sim.runner import Episode
from quadpend.sim.score import score
from quadpend.sim.setup import build

_BALANCE_RANGES = {"r": (-0.02, 0.02), "s": (-0.02, 0.02), "x": (-0.2, 0.2), "y": (-0.2, 0.2),
                   "beta": (-0.05, 0.05), "gamma": (-0.05, 0.05)}


class _NoController:
    """The env's policy lives outside: the setup is built with this stand-in for the scenario's
    controller (never stepped)."""

    def reset(self) -> None:
        pass

    def step(self, meas, ref):  # pragma: no cover - never called
        raise RuntimeError("the environment's actions come from step(action)")


class QuadpendEnv(gym.Env):
    """A scenario as a Gymnasium environment (see the module docstring for spaces and signals).

    Args:
        scenario: a shipped name, a YAML path, a mapping or a Scenario.
        randomize: ``{state name: (low, high)}``: on every reset the initial state is the scenario's
            ``x0`` plus a uniform draw from these ranges (from the env's ``np_random``).
        reward_weights: ``{"Q": weight, "R": weight}`` (see :func:`~quadpend.controllers.design.weight_matrix`).
        overrides: dotted overrides applied to the scenario (as in :func:`quadpend.simulate`).
        render_mode: ``"rgb_array"`` (MuJoCo's offscreen renderer: needs an OpenGL context, e.g.
            ``MUJOCO_GL=egl`` with the system's libEGL) or ``"rerun"`` (each render() logs the scene
            to ``rerun_path``).
    """

    metadata = {"render_modes": ["rgb_array", "rerun"]}

    def __init__(self, scenario: Any = "lqr_hover", *, randomize: Mapping[str, tuple[float, float]] | None = None,
                 reward_weights: Mapping[str, Any] | None = None, overrides: Mapping[str, Any] | None = None,
                 render_mode: str | None = None, rerun_path: str | Path = "runs/env.rrd",
                 width: int = 480, height: int = 360):
        self.scenario = load_scenario(scenario, overrides=overrides)
        self.setup = build(self.scenario, str(scenario) if isinstance(scenario, (str, Path)) else "<scenario>",
                           controller=_NoController())
        self.episode = Episode(self.setup)
        self.channels = self.setup.sensors.names
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.scenario.timing.ctrl_dt_s)}
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (len(self.channels),), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (INPUTS.size,), np.float64)
        self.lo, self.hi = self.setup.context.u_lower_N, self.setup.context.u_upper_N
        w = dict(reward_weights or {})
        unknown = set(w) - {"Q", "R", "alive"}
        if unknown:
            raise ValueError(f"reward_weights: unknown keys {sorted(unknown)}; known: Q, R, alive")
        self.alive = float(w.get("alive", 0.0))
        self.Q = weight_matrix(w.get("Q", 1.0), STATES)
        self.R = weight_matrix(w.get("R", 0.1), INPUTS)
        self.randomize = dict(randomize or {})
        for n in self.randomize:
            STATES.index(n)
        self._x0 = self.setup.x0.copy()
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r}; available: {self.metadata['render_modes']}")
        self.render_mode, self.rerun_path, self.size = render_mode, Path(rerun_path), (width, height)
        self._renderer = self._rec = None
        self._ref: ReferenceSample | None = None

    # ---- Gymnasium API ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:  # the scenario's own streams (sensor noise, gusts) restart from this seed
            self.setup = build(self.scenario.model_copy(update={"seed": int(seed)}), self.setup.source,
                               controller=_NoController())
            self.episode = Episode(self.setup)
        x0 = self._x0.copy()
        for n, (a, b) in self.randomize.items():
            x0[STATES.index(n)] += self.np_random.uniform(a, b)
        self.setup.x0 = x0
        self.episode.reset()
        meas, self._ref = self.episode.observe()
        return meas.y.copy(), self._info()

    def step(self, action):
        a = np.clip(np.asarray(action, float), -1.0, 1.0)
        return self.step_newtons(self.lo + (a + 1.0) / 2.0 * (self.hi - self.lo))

    def step_newtons(self, u_N: np.ndarray):
        """:meth:`step` with the command given as rotor-thrust deviations (4,) in N (not scaled; the
        runner clips them to the band as for any controller)."""
        u = np.asarray(u_N, float)
        ep = self.episode
        k = ep.k
        ep.apply(u)
        obs = None
        if ep.status == "ok" and not ep.done:
            got = ep.observe()
            if got is not None:
                meas, self._ref = got
                obs = meas.y.copy()
        x = self.setup.plant.state()
        if obs is None:  # the run ended: the last observation is the noise-free measurement of the state
            obs = self.setup.sensors.clean(x) if np.all(np.isfinite(x)) else np.zeros(len(self.channels))
        e = state_error(x, self._ref.x_ref) if np.all(np.isfinite(x)) else np.full(STATES.size, 1e3)
        ua = ep.u_app[k]
        reward = self.alive - float(e @ self.Q @ e + ua @ self.R @ ua) * self.scenario.timing.ctrl_dt_s
        terminated = ep.status in ("fell", "diverged")
        truncated = ep.status == "ok" and ep.k >= ep.K
        if self.render_mode == "rerun":
            self.render()
        return obs, reward, terminated, truncated, self._info()

    def _info(self) -> dict:
        ep = self.episode
        k = max(ep.k - 1, 0)
        return {"x_true": self.setup.plant.state(), "x_ref": self._ref.x_ref.copy(),
                "t_s": ep.k * self.scenario.timing.ctrl_dt_s, "u_applied_N": ep.u_app[k].copy(),
                "valid": ep.valid[min(ep.k, ep.K - 1)].copy(), "channels": self.channels,
                "status": ep.status, "message": ep.message}

    def render(self):
        if self.render_mode == "rgb_array":
            import mujoco

            plant = self.setup.plant
            if self._renderer is None:
                self._renderer = mujoco.Renderer(plant.model, self.size[1], self.size[0])
                self._camera = mujoco.MjvCamera()
                self._camera.distance, self._camera.elevation, self._camera.azimuth = 3.0, -20.0, 135.0
            self._camera.lookat[:] = plant.data.qpos[plant.map.q_pos_W]
            self._renderer.update_scene(plant.data, self._camera)
            return self._renderer.render()
        if self.render_mode == "rerun":
            import rerun as rr

            if self._rec is None:
                self.rerun_path.parent.mkdir(parents=True, exist_ok=True)
                self._rec = rr.RecordingStream("quadpend-env", recording_id=self.scenario.name)
                self._rec.set_log_time_enabled(False)
                self._rec.save(str(self.rerun_path))
            plant, rec = self.setup.plant, self._rec
            q = plant.data.qpos
            rec.set_time("sim_time", duration=float(plant.data.time))
            rec.log("world/vehicle", rr.Transform3D(translation=q[plant.map.q_pos_W],
                                                    quaternion=np.roll(q[plant.map.q_quat_WB], -1)))
            x = plant.state()
            for name in ("x", "y", "z", "r", "s"):
                rec.log(f"states/true/{name}", rr.Scalars(float(x[STATES.index(name)])))
            return None
        return None

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._rec is not None:
            self._rec.flush()
            self._rec.disconnect()
            self._rec = None

    # ---- scoring ------------------------------------------------------------------------------
    def trajectory(self):
        """The :class:`~quadpend.sim.trajectory.Trajectory` of the current episode so far."""
        return self.episode.trajectory()


def evaluate(policy: Callable[[np.ndarray, dict], np.ndarray], scenario: Any = "lqr_hover", *,
             out: str | Path | None = None, record: bool = False, seed: int | None = None,
             overrides: Mapping[str, Any] | None = None, actions: str = "scaled") -> Result:
    """Run ``policy(obs, info) -> action`` for one episode of ``scenario`` and score it exactly as
    ``quadpend run`` scores a shipped controller: the :class:`~quadpend.pipeline.Result` (its
    ``metrics`` is the same document), written to ``out`` as ``<name>.metrics.json`` (and ``.rrd``
    with ``record``) when given. ``actions="newtons"``: the policy returns thrust deviations in N.
    """
    import time

    env = QuadpendEnv(scenario, overrides=overrides)
    obs, info = env.reset(seed=seed if seed is not None else env.scenario.seed)
    perf = time.perf_counter
    wall0 = perf()
    done = False
    while not done:
        k, c0 = env.episode.k, perf()
        a = np.asarray(policy(obs, info), float)
        compute_s = perf() - c0
        obs, _, terminated, truncated, info = env.step_newtons(a) if actions == "newtons" else env.step(a)
        env.episode.compute[k] = compute_s
        done = terminated or truncated
    env.episode.wall_s = perf() - wall0
    tr = env.trajectory()
    res = Result(env.scenario, env.setup.source, env.setup, tr, metrics_document(env.scenario, env.setup.source,
                                                                                   score(env.setup, tr)))
    env.close()
    if out is not None:
        res.save(out, recording=record)
    return res


def controller_policy(controller) -> Callable[[np.ndarray, dict], np.ndarray]:
    """A quadpend controller (``reset``/``step``) as a policy for :func:`evaluate` with
    ``actions="newtons"`` (its measurement is the observation; its reference comes from ``info``)."""
    def policy(obs: np.ndarray, info: dict) -> np.ndarray:
        if info["t_s"] == 0.0:
            controller.reset()
        meas = Measurement(info["t_s"], info["channels"], obs, info["valid"])
        return controller.step(meas, ReferenceSample(info["t_s"], info["x_ref"])).u_N

    return policy


for _id, _kw in (("quadpend/Balance-v0", {"scenario": "lqr_hover", "randomize": _BALANCE_RANGES}),
                 ("quadpend/Track-v0", {"scenario": "paper/fig11_output_mpc"})):
    if _id not in gym.registry:
        gym.register(_id, entry_point="quadpend.envs:QuadpendEnv", kwargs=_kw)

__all__ = ["QuadpendEnv", "evaluate", "controller_policy", "Command"]
