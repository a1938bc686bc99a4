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

import math
import os
import uuid
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, cast

import gymnasium as gym
import numpy as np

from quadpend.controllers.design.context import weight_matrix
from quadpend.core.interface import Command, Controller, Measurement, ReferenceSample
from quadpend.core.layout import INPUTS, STATES
from quadpend.pipeline import Result, ScenarioError, _load, metrics_document
from quadpend.sim.metrics import state_error
from quadpend.sim.runner import Episode, unpack_command
from quadpend.sim.score import score
from quadpend.sim.setup import build

if TYPE_CHECKING:
    import rerun as rr

#: The randomised start of ``quadpend/Balance-v0``: uniform offsets added to lqr_hover's x0 (m, rad).
BALANCE_RANGES = {
    "r": (-0.02, 0.02),
    "s": (-0.02, 0.02),
    "x": (-0.2, 0.2),
    "y": (-0.2, 0.2),
    "beta": (-0.05, 0.05),
    "gamma": (-0.05, 0.05),
}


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
        reward_weights: ``{"Q": weight, "R": weight}`` (see :func:`~quadpend.controllers.design.context.weight_matrix`).
        overrides: dotted overrides applied to the scenario (as in :func:`quadpend.simulate`).
        observe_reference: append the 16-state reference ``x_ref`` (and the circle's radius, rate
            and phase when there is one) to the observation, so a learner sees setpoint steps.
        render_mode: ``"rgb_array"`` (MuJoCo's offscreen renderer: needs an OpenGL context, e.g.
            ``MUJOCO_GL=egl`` with the system's libEGL) or ``"rerun"`` (each step logs the scene
            to ``rerun_path``, required then).

    Attributes:
        hover_action: (4,) the action of zero thrust deviation (0 only for a symmetric band).
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array", "rerun"]}  # noqa: RUF012 - gymnasium.Env declares it an instance attribute (__init__ adds render_fps per instance)

    def __init__(
        self,
        scenario: Any = "lqr_hover",
        *,
        randomize: Mapping[str, tuple[float, float]] | None = None,
        reward_weights: Mapping[str, Any] | None = None,
        overrides: Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        rerun_path: str | Path | None = None,
        width: int = 480,
        height: int = 360,
        observe_reference: bool = False,
    ):
        self.scenario, source = _load(scenario, None, overrides, None)
        self.setup = build(self.scenario, source, controller=_NoController())
        self.episode = Episode(self.setup)
        self.channels = self.setup.sensors.names
        self.observe_reference = bool(observe_reference)
        self._n_extra = (
            (STATES.size + (3 if self.scenario.references.circle is not None else 0)) if observe_reference else 0
        )
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.scenario.timing.ctrl_dt_s)}
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (len(self.channels) + self._n_extra,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (INPUTS.size,), np.float64)
        self.lo, self.hi = self.setup.context.u_lower_N, self.setup.context.u_upper_N
        self.hover_action = 2.0 * (0.0 - self.lo) / (self.hi - self.lo) - 1.0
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
        if render_mode == "rerun" and rerun_path is None:
            raise ValueError("render_mode='rerun' needs rerun_path= (the .rrd file to write)")
        self.render_mode, self.size = render_mode, (width, height)
        self.rerun_path = Path(rerun_path) if rerun_path is not None else None
        self._renderer: Any = None  # a mujoco.Renderer (mujoco publishes no types), made on the first render
        self._rec: rr.RecordingStream | None = None  # the render_mode="rerun" recording, opened on the first render
        self._ref: ReferenceSample | None = None
        self._over = True  # an episode has ended (or none started): step() needs a reset()
        self._episodes = 0

    # ---- Gymnasium API ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if options:
            raise ValueError(f"reset(options=...): this environment takes none, got {sorted(options)}")
        first = self._np_random is None
        super().reset(seed=seed)
        if seed is not None or first:
            # the scenario's own streams (sensor noise, gusts) restart from this seed; an unseeded
            # first reset draws one from the env's generator, so unseeded envs differ
            s = int(seed) if seed is not None else int(self.np_random.integers(2**31 - 1))
            self.setup = build(
                self.scenario.model_copy(update={"seed": s}), self.setup.source, controller=_NoController()
            )
            self.episode = Episode(self.setup)
        x0 = self._x0.copy()
        for n, (a, b) in self.randomize.items():
            x0[STATES.index(n)] += self.np_random.uniform(a, b)
        self.setup.x0 = x0
        self.episode.reset()
        self._episodes += 1
        self._over = False
        got = self.episode.observe()
        if got is None:  # the start is already beyond a termination bound: the first step terminates
            self._ref = self.setup.reference.at(0.0)
            obs = self._final_measurement()
        else:
            meas, self._ref = got
            obs = meas.y.copy()
        if self.render_mode == "rerun":
            self.render()
        return self._observation(obs), self._info()

    def _observation(self, y: np.ndarray) -> np.ndarray:
        if not self.observe_reference:
            return y
        assert self._ref is not None  # reset() sets it
        ex = self._ref.extras
        circle = (
            [ex.get("radius_m", 0.0), ex.get("omega_radps", 0.0), ex.get("theta_rad", 0.0)]
            if self._n_extra > STATES.size
            else []
        )
        return np.concatenate([y, self._ref.x_ref, circle])

    def _final_measurement(self) -> np.ndarray:
        """What the sensors read at the end of the episode (noise included; not recorded)."""
        x = self.episode.state()
        if not np.all(np.isfinite(x)):
            return np.zeros(len(self.channels))
        return self.setup.sensors.measure(self.episode.t_end_s, x).y.copy()

    def step(self, action):
        a = np.asarray(action, dtype=float)
        if a.shape != (INPUTS.size,):
            raise ValueError(f"action has shape {a.shape}, expected ({INPUTS.size},)")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action {a} is not finite")
        a = np.clip(a, -1.0, 1.0)
        return self.step_newtons(self.lo + (a + 1.0) / 2.0 * (self.hi - self.lo))

    def step_newtons(self, u_N: np.ndarray, _info: dict | None = None, _x_hat: np.ndarray | None = None):
        """:meth:`step` with the command given as rotor-thrust deviations (4,) in N (not scaled; the
        runner clips them to the band as for any controller)."""
        self._check_running()
        u = np.asarray(u_N, dtype=float)
        if u.shape != (INPUTS.size,) or not np.all(np.isfinite(u)):
            raise ValueError(f"command must be {INPUTS.size} finite thrust deviations in N, got {u_N!r}")
        period = self._begin(u, _info, _x_hat)
        if period is not None:
            self.episode.step_period(period)
        obs, reward, terminated, truncated, x = self._end()
        if self.render_mode == "rerun":
            self.render()
        return obs, reward, terminated, truncated, self._info(x)

    # ---- one step in two halves: the vector env steps the physics between them for every env at once
    def _check_running(self) -> None:
        if self._over:
            raise RuntimeError(
                "no episode has started: call reset() first"
                if self._episodes == 0
                else "the episode is over (terminated or truncated): call reset()"
            )

    def _begin(self, u: np.ndarray, info: dict | None = None, x_hat: np.ndarray | None = None):
        """The command half of a step: ``u`` (4,) N, checked by the caller; returns the control period
        whose physics is to be stepped (None: the episode has ended, none is)."""
        ep = self.episode
        self._k = ep.k
        return ep.begin(u, info, x_hat) if ep.status == "ok" else None

    def _end(self) -> tuple[np.ndarray, float, bool, bool, np.ndarray]:
        """The outcome half of a step, once its physics has been stepped: (observation, reward,
        terminated, truncated, the true state (16,) it ended at)."""
        ep, k = self.episode, self._k
        obs = None
        if ep.status == "ok" and not ep.done:
            got = ep.observe()
            if got is not None:
                meas, self._ref = got
                obs = meas.y.copy()
        vals = ep._last_state()[0]  # (what MuJoCo holds, computed once per period; plain floats)
        x = np.array(vals)
        if obs is None:  # the episode ends here: the sensors' reading of the final state
            obs = self._final_measurement()
        assert self._ref is not None  # reset() sets it (an episode is running)
        e = state_error(x, self._ref.x_ref) if all(map(math.isfinite, vals)) else np.full(STATES.size, 1e3)
        ua = ep.u_app[min(k, ep.K - 1)]
        ua = np.zeros(INPUTS.size) if not all(map(math.isfinite, ua.tolist())) else ua
        reward = self.alive - float(e @ self.Q @ e + ua @ self.R @ ua) * self.scenario.timing.ctrl_dt_s
        terminated = ep.status != "ok"
        truncated = ep.status == "ok" and ep.k >= ep.K
        self._over = terminated or truncated
        return self._observation(obs), reward, terminated, truncated, x

    def _info(self, x_true: np.ndarray | None = None) -> dict:
        ep = self.episode
        k = max(ep.k - 1, 0)
        assert self._ref is not None  # reset() sets it
        return {
            "x_true": self.episode.state() if x_true is None else x_true,
            "x_ref": self._ref.x_ref.copy(),
            "reference_extras": dict(self._ref.extras),
            "t_s": ep.t_end_s if ep.status != "ok" else ep.k * self.scenario.timing.ctrl_dt_s,
            "u_applied_N": ep.u_app[k].copy(),
            "valid": ep.valid[min(ep.k, ep.K - 1)].copy(),
            "channels": self.channels,
            "status": ep.status,
            "message": ep.message,
        }

    def render(self):
        if self.render_mode == "rgb_array":
            import mujoco

            plant = self.setup.plant
            if self._renderer is None:
                if not (os.environ.get("MUJOCO_GL") or os.environ.get("DISPLAY")):
                    raise RuntimeError(
                        "render_mode='rgb_array' needs an OpenGL context: headless, set MUJOCO_GL=egl "
                        "(Debian: libegl1) or MUJOCO_GL=osmesa (libosmesa6) before importing mujoco"
                    )
                try:
                    self._renderer = mujoco.Renderer(plant.model, self.size[1], self.size[0])
                except Exception as e:  # noqa: BLE001 - any failure to make a GL context, e.g. PyOpenGL's NullFunctionError when libOSMesa is missing
                    gl = os.environ.get("MUJOCO_GL", "the display")
                    raise RuntimeError(
                        f"render_mode='rgb_array': no OpenGL context with {gl} ({type(e).__name__}: "
                        f"{e}); headless, install libegl1 for MUJOCO_GL=egl or libosmesa6 for "
                        f"MUJOCO_GL=osmesa"
                    ) from None
                self._camera = mujoco.MjvCamera()
                self._camera.distance, self._camera.elevation, self._camera.azimuth = 3.0, -20.0, 135.0
                self._floor_z_m = float(plant.data.qpos[plant.map.q_pos_W][2]) - FLOOR_BELOW_START_M
            # aimed at the middle of the rod (rod and vehicle in view), following the vehicle
            g = self.setup.geometry
            self._camera.lookat[:] = plant.data.qpos[plant.map.q_pos_W] + [
                0.0,
                0.0,
                g["pivot_offset_m"] + 0.5 * g["rod_length_m"],
            ]
            self._renderer.update_scene(plant.data, self._camera)
            _add_floor(self._renderer.scene, z_m=self._floor_z_m)
            return self._renderer.render()
        if self.render_mode == "rerun":
            import rerun as rr

            if self._rec is None:
                from quadpend.core import fsio

                assert self.rerun_path is not None  # required with render_mode="rerun" (__init__)
                fsio.out_folder(self.rerun_path.parent, what="rerun_path's folder")
                self._staged = fsio.Staged(self.rerun_path, ".rrd")  # in place at close(), whole
                self._rec = rr.RecordingStream(
                    "quadpend-env", recording_id=f"{self.scenario.name}-{uuid.uuid4().hex[:8]}"
                )
                self._rec.set_log_time_enabled(False)
                self._rec.save(str(self._staged.tmp))
            plant, rec = self.setup.plant, self._rec
            q = plant.data.qpos
            rec.set_time("episode", sequence=self._episodes)
            rec.set_time("sim_time", duration=float(plant.data.time))
            rec.log(
                "world/vehicle",
                rr.Transform3D(translation=q[plant.map.q_pos_W], quaternion=np.roll(q[plant.map.q_quat_WB], -1)),
            )
            x = plant.state()
            for name in ("x", "y", "z", "r", "s"):
                rec.log(f"states/{name}/true", rr.Scalars(float(x[STATES.index(name)])))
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
            self._staged.commit()

    # ---- scoring ------------------------------------------------------------------------------
    def trajectory(self):
        """The :class:`~quadpend.sim.trajectory.Trajectory` of the current episode so far."""
        return self.episode.trajectory()


def evaluate(
    policy: Callable[[np.ndarray, dict], Any],
    scenario: Any = "lqr_hover",
    *,
    out: str | Path | None = None,
    record: bool = False,
    seed: int | None = None,
    overrides: Mapping[str, Any] | None = None,
    actions: str = "scaled",
) -> Result:
    """Run ``policy(obs, info)`` for one episode of ``scenario`` and score it exactly as ``quadpend
    run`` scores a shipped controller: the :class:`~quadpend.pipeline.Result` (its ``metrics`` is the
    same document), written to ``out`` as ``<name>.metrics.json`` (and ``.rrd`` with ``record``).

    The policy returns an action in [-1, 1] (``actions="scaled"``), thrust deviations in N
    (``actions="newtons"``), or a :class:`~quadpend.core.interface.Command` (newtons, with its
    diagnostics and state estimate recorded, as :func:`controller_policy` does). An action that is
    not finite or not of shape (4,) ends the run with status ``error``, as a controller's would.
    """
    import time

    if actions not in ("scaled", "newtons"):
        raise ValueError(f"actions: 'scaled' or 'newtons', got {actions!r}")
    env = QuadpendEnv(scenario, overrides=overrides)
    obs, info = env.reset(seed=seed if seed is not None else env.scenario.seed)
    ctrl = getattr(policy, "controller", None)
    if ctrl is not None:  # its declared diagnostics and terminal set, for the recording and metrics
        env.setup.controller = ctrl
    ep = env.episode
    perf = time.perf_counter
    wall0 = perf()
    done = ep.status != "ok"
    while not done:
        k, c0 = ep.k, perf()
        try:  # a policy's bug ends the episode with status error, as a controller's does in quadpend run
            out_ = policy(obs, info)
        except (Exception, SystemExit) as e:  # noqa: BLE001 - (a policy calling sys.exit ends its episode only)
            ep.end("error", f"policy raised {type(e).__name__} at t = {ep.t_s:.2f} s: {e}")
            break
        try:
            if isinstance(out_, Command):  # the runner's own checks (shape, real numbers, info, x_hat)
                u, diag, xh = unpack_command(out_, INPUTS.size, STATES.size)
            else:
                a, diag, xh = np.asarray(out_), None, None
                if a.dtype.kind not in "fiu" or a.shape != (INPUTS.size,) or not np.all(np.isfinite(a)):
                    raise ValueError(f"the policy returned {out_!r}: not {INPUTS.size} finite real numbers")
                a = a.astype(float)
                u = a if actions == "newtons" else env.lo + (np.clip(a, -1, 1) + 1.0) / 2.0 * (env.hi - env.lo)
        except Exception as e:  # noqa: BLE001 - not an action (ValueError, TypeError; or its __array__ raised)
            ep.end(
                "error",
                f"{e if isinstance(e, (ValueError, TypeError)) else f'{type(e).__name__}: {e}'} at t = {ep.t_s:.2f} s",
            )
            break
        compute_s = perf() - c0
        try:
            obs, _, terminated, truncated, info = env.step_newtons(u, diag, xh)
        except ValueError as e:  # a command the env refuses
            ep.end("error", f"{e} at t = {ep.t_s:.2f} s")
            break
        except Exception:  # noqa: BLE001 - a bug inside the period: the episode has ended as error, with its data
            break
        ep.compute[k] = compute_s
        done = terminated or truncated
    ep.wall_s = perf() - wall0
    tr = env.trajectory()
    scn = env.setup.scenario  # with the seed the episode ran with
    res = Result(scn, env.setup.source, env.setup, tr, metrics_document(scn, env.setup.source, score(env.setup, tr)))
    env.close()
    if out is not None:
        res.save(out, recording=record)
    return res


#: the rgb_array frame's floor, this far below the vehicle's start altitude, m (drawn only: the model
#: has no floor, so nothing collides with it and the physics is unchanged)
FLOOR_BELOW_START_M = 1.0


def load_policy(ref: str) -> Callable[[np.ndarray, dict], Any]:
    """The policy function ``package.module:function`` names, imported under the controller
    registry's rules (no standard library, nothing found only in the current folder, none with
    ``QUADPEND_IMPORT_CONTROLLERS=0``); a :class:`~quadpend.pipeline.ScenarioError` says why not."""
    from quadpend.controllers import registry

    try:
        _, obj = registry.import_object(ref, "policy")
    except registry.UnknownControllerError as e:
        raise ScenarioError("", "policy", str(e).strip("'\"")) from None
    if not callable(obj):
        raise ScenarioError("", "policy", f"{ref!r} is not callable")
    return obj


def _add_floor(scene, z_m: float, half_size_m: float = 20.0) -> None:
    """Draw a grey ground plane at world height ``z_m`` into a MuJoCo scene (a visual geom appended
    after ``update_scene``: the rendered frame has a floor, the model and its physics none)."""
    import mujoco

    if scene.ngeom >= scene.maxgeom:
        return
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(
        g,
        mujoco.mjtGeom.mjGEOM_PLANE,
        np.array([half_size_m, half_size_m, 0.5]),
        np.array([0.0, 0.0, z_m]),
        np.eye(3).ravel(),
        np.array([0.55, 0.58, 0.62, 1.0], dtype=np.float32),
    )
    scene.ngeom += 1


class ControllerPolicy(Protocol):
    """A policy made of a quadpend controller (:func:`controller_policy`): called as ``policy(obs, info)``,
    the controller it runs as its ``controller``."""

    controller: Controller

    def __call__(self, obs: np.ndarray, info: dict) -> Command: ...


def controller_policy(controller: Any, scenario: Any = "lqr_hover") -> ControllerPolicy:
    """A quadpend controller as a policy for :func:`evaluate`: its measurement is the observation,
    its reference (with the circle's extras) comes from ``info``; it returns the controller's
    :class:`Command`, so its diagnostics are recorded too.

    ``controller``: an object with ``reset``/``step``, or what :func:`quadpend.make_controller` takes
    (a config, a ``{type: ...}`` mapping, a type name, a registered class), then built for
    ``scenario`` (give the one you evaluate on: the design uses its timing, band and sensors)."""
    from collections.abc import Mapping

    from quadpend.controllers.config import ControllerConfig

    if isinstance(controller, (ControllerConfig, Mapping, str, type)):
        from quadpend.pipeline import make_controller

        controller = make_controller(controller, scenario)
    elif not (callable(getattr(controller, "step", None)) and callable(getattr(controller, "reset", None))):
        raise TypeError(
            f"controller_policy takes a controller (reset/step) or a controller config, got {type(controller).__name__}"
        )

    def policy(obs: np.ndarray, info: dict) -> Command:
        if info["t_s"] == 0.0:
            controller.reset()
        meas = Measurement(info["t_s"], info["channels"], obs, info["valid"])
        return controller.step(meas, ReferenceSample(info["t_s"], info["x_ref"], info["reference_extras"]))

    made = cast(ControllerPolicy, policy)  # (a function, given its controller attribute here)
    made.controller = controller
    return made


class QuadpendVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` :class:`QuadpendEnv` of one scenario stepped together: one :meth:`step` advances
    every env's physics in one ``mujoco.rollout`` call (:class:`~quadpend.sim.batch.BatchPhysics`,
    ``nthread`` worker threads), each env's command, latency, disturbances, sensors and reward on
    its own :class:`~quadpend.sim.runner.Episode` as a single env steps them. Env ``i`` is bit for bit
    the single env reset with the same seed and given the same actions (tested).

    Spaces and signals: those of :class:`QuadpendEnv`, batched: ``observations`` (num_envs, n_obs),
    ``actions`` (num_envs, 4) in [-1, 1], ``rewards`` (num_envs,) float64, ``terminations`` and
    ``truncations`` (num_envs,) bool. ``infos`` holds Gymnasium's vector layout, one array per key with
    a boolean mask ``_key``: ``x_true`` (num_envs, 16), ``x_ref`` (num_envs, 16), ``t_s`` (num_envs,),
    ``u_applied_N`` (num_envs, 4), ``valid`` (num_envs, n_channels), ``status`` and ``message``
    (object arrays of str), and ``reference_extras`` (a dict of (num_envs,) arrays: the circle's
    radius, rate and phase, when there is a circle). The channel names are :attr:`channels`.

    Autoreset: **next-step**, Gymnasium's default (``gymnasium.vector.AutoresetMode.NEXT_STEP``, as
    ``SyncVectorEnv`` and ``AsyncVectorEnv``): the step on which env ``i`` terminates or truncates
    returns its last observation; on the next :meth:`step` env ``i`` ignores its action and is
    reset (unseeded: its generator continues), returning the reset observation and info with
    reward 0 and terminated = truncated = False. ``reset(options={"reset_mask": mask})`` resets only
    the masked envs.

    Args:
        num_envs: how many envs (at least 1).
        scenario, randomize, reward_weights, overrides, observe_reference: as :class:`QuadpendEnv`,
            the same for every env (each env draws its own start and noise from its own seed).
        nthread: the rollout's worker threads (default: one per core this process may use).
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 - gymnasium's VectorEnv declares it an instance attribute (__init__ adds render_fps per instance)
        "autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP,
        "render_modes": [],
    }

    def __init__(
        self,
        num_envs: int,
        scenario: Any = "lqr_hover",
        *,
        randomize: Mapping[str, tuple[float, float]] | None = None,
        reward_weights: Mapping[str, Any] | None = None,
        overrides: Mapping[str, Any] | None = None,
        observe_reference: bool = False,
        nthread: int | None = None,
    ):
        from quadpend.sim.batch import BatchPhysics

        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.num_envs = int(num_envs)
        kw: dict[str, Any] = dict(
            randomize=randomize, reward_weights=reward_weights, overrides=overrides, observe_reference=observe_reference
        )
        self.envs = [QuadpendEnv(scenario, **kw) for _ in range(self.num_envs)]
        env0 = self.envs[0]
        self.scenario, self.channels = env0.scenario, env0.channels
        self.single_observation_space = env0.observation_space
        self.single_action_space = env0.action_space
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.metadata = {**self.metadata, "render_fps": env0.metadata["render_fps"]}
        self.render_mode = None
        self.hover_action = np.stack([e.hover_action for e in self.envs])  # (num_envs, 4)
        self._lo = np.stack([e.lo for e in self.envs])
        self._hi = np.stack([e.hi for e in self.envs])
        self._extras = tuple(env0.setup.reference.at(0.0).extras)
        self._physics = BatchPhysics(nthread)
        obs_shape = self.single_observation_space.shape
        assert obs_shape is not None  # (a Box has its shape)
        self._obs = np.zeros((self.num_envs, *obs_shape))
        self._autoreset = np.zeros(self.num_envs, bool)
        self._started = False

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict | None = None):
        """Reset every env (or those of ``options["reset_mask"]``): ``seed`` None (each env its own
        draw), an int (env ``i`` gets ``seed + i``, as Gymnasium's vector envs) or one per env."""
        N = self.num_envs
        if seed is None:
            seeds: list = [None] * N
        elif isinstance(seed, bool):  # (an int to Python, no seed here: as list(True), a TypeError)
            raise TypeError(f"reset(seed=...) takes None, an int or one seed per env, got {seed!r}")
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(N)]
        else:
            seeds = list(seed)
            if len(seeds) != N:
                raise ValueError(f"reset(seed=[...]) needs one seed per env ({N}), got {len(seeds)}")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if options:
            raise ValueError(f"reset(options=...): only reset_mask, got {sorted(options)}")
        if mask is None:
            mask = np.ones(N, bool)
        elif not isinstance(mask, np.ndarray) or mask.shape != (N,) or mask.dtype != np.bool_ or not mask.any():
            raise ValueError(f"options['reset_mask'] must be a numpy bool array of shape ({N},) with a True")
        elif not self._started and not mask.all():
            raise RuntimeError("the first reset() resets every env (no reset_mask)")
        infos = self._new_infos(mask)
        for i in np.flatnonzero(mask).tolist():
            obs, _ = self.envs[i].reset(seed=seeds[i])
            self._obs[i] = obs
            self._put_info(infos, i, self.envs[i].episode.state())
        self._autoreset[mask] = False
        self._started = True
        return self._obs.copy(), infos

    def step(self, actions):
        """One control period of every env (see the class docstring for autoreset)."""
        if not self._started:
            raise RuntimeError("no episode has started: call reset() first")
        N = self.num_envs
        a = np.asarray(actions, dtype=float)
        if a.shape != (N, INPUTS.size):
            raise ValueError(f"actions have shape {a.shape}, expected ({N}, {INPUTS.size})")
        if not np.isfinite(a).all():
            raise ValueError(f"actions are not finite: env(s) {np.flatnonzero(~np.isfinite(a).all(axis=1)).tolist()}")
        u = self._lo + (np.clip(a, -1.0, 1.0) + 1.0) / 2.0 * (self._hi - self._lo)  # as QuadpendEnv.step, per row
        resets = self._autoreset.tolist()
        periods = []
        for i, env in enumerate(self.envs):
            if not resets[i]:
                env._check_running()
                period = env._begin(u[i])
                if period is not None:
                    periods.append((env.episode, period))
        errors = self._physics.step(periods)
        raised = next((e for e in errors if e is not None), None)
        if raised is not None:  # a bug inside a period (a disturbance, a fault model): as a single env raises it
            raise raised
        rewards = np.zeros(N)
        term, trunc = np.zeros(N, bool), np.zeros(N, bool)
        infos = self._new_infos(None)
        obs_buf = self._obs
        for i, env in enumerate(self.envs):
            if resets[i]:
                obs, _ = env.reset()
                x = env.episode.state()
            else:
                obs, rewards[i], term[i], trunc[i], x = env._end()
            obs_buf[i] = obs
            self._put_info(infos, i, x)
        np.logical_or(term, trunc, out=self._autoreset)
        return obs_buf.copy(), rewards, term, trunc, infos

    def _new_infos(self, mask: np.ndarray | None) -> dict:
        N, nch = self.num_envs, len(self.channels)
        m = np.ones(N, bool) if mask is None else mask.copy()
        infos: dict[str, Any] = {
            "x_true": np.zeros((N, STATES.size)),
            "x_ref": np.zeros((N, STATES.size)),
            "t_s": np.zeros(N),
            "u_applied_N": np.zeros((N, INPUTS.size)),
            "valid": np.zeros((N, nch), bool),
            "status": np.full(N, None, dtype=object),
            "message": np.full(N, None, dtype=object),
        }
        for key in list(infos):
            infos[f"_{key}"] = m.copy()
        infos["reference_extras"] = {k: np.zeros(N) for k in self._extras}
        infos["reference_extras"].update({f"_{k}": m.copy() for k in self._extras})
        infos["_reference_extras"] = m.copy()
        return infos

    def _put_info(self, infos: dict, i: int, x: np.ndarray) -> None:
        """Env ``i``'s info (what :meth:`QuadpendEnv._info` holds) into the vector infos."""
        env = self.envs[i]
        ep = env.episode
        k = max(ep.k - 1, 0)
        ref = env._ref
        assert ref is not None  # reset() sets it
        infos["x_true"][i] = x
        infos["x_ref"][i] = ref.x_ref
        infos["t_s"][i] = ep.t_end_s if ep.status != "ok" else ep.k * env.scenario.timing.ctrl_dt_s
        infos["u_applied_N"][i] = ep.u_app[k]
        infos["valid"][i] = ep.valid[min(ep.k, ep.K - 1)]
        infos["status"][i], infos["message"][i] = ep.status, ep.message
        if self._extras:
            ex = infos["reference_extras"]
            for key, v in ref.extras.items():
                ex[key][i] = v

    def close_extras(self, **kwargs) -> None:
        for env in self.envs:
            env.close()
        self._physics.close()


def make_vec(task: Any = "quadpend/Balance-v0", num_envs: int = 8, **kwargs) -> QuadpendVectorEnv:
    """A :class:`QuadpendVectorEnv` of ``num_envs`` envs: ``task`` is a registered id
    (``quadpend/Balance-v0``: its keyword arguments, updated by ``kwargs``) or a scenario (a shipped
    name, a YAML path, a mapping or a Scenario; ``kwargs`` as :class:`QuadpendVectorEnv`).
    ``gymnasium.make_vec(id, num_envs, vectorization_mode="vector_entry_point")`` gives the same."""
    if isinstance(task, str) and task in gym.registry and task.startswith("quadpend/"):
        spec = gym.registry[task]
        kw = {**spec.kwargs, **kwargs}
        return QuadpendVectorEnv(num_envs, **kw)
    return QuadpendVectorEnv(num_envs, task, **kwargs)


# the registered tasks pay 1 per step survived, so balancing beats an early fall for a learner
_TASK_REWARD = {"Q": 1.0, "R": 0.1, "alive": 1.0}
for _id, _kw in (
    ("quadpend/Balance-v0", {"scenario": "lqr_hover", "randomize": BALANCE_RANGES, "reward_weights": _TASK_REWARD}),
    ("quadpend/Track-v0", {"scenario": "paper/fig11_output_mpc", "reward_weights": _TASK_REWARD}),
):
    if _id not in gym.registry:
        gym.register(
            _id,
            entry_point="quadpend.envs:QuadpendEnv",
            vector_entry_point="quadpend.envs:QuadpendVectorEnv",
            kwargs=_kw,
        )

__all__ = ["Command", "QuadpendEnv", "QuadpendVectorEnv", "controller_policy", "evaluate", "make_vec"]
