"""The closed loop: the controller runs every ``ctrl_dt_s`` and its command is held (ZOH) over the
physics substeps; disturbances act per physics step; the true state is kept at every physics step."""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Generator, Sequence

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from quadpend.core.interface import declared_diagnostics, diagnostic_key_problem
from quadpend.core.layout import INPUTS, STATES
from quadpend.plant.mapping import pendulum_cos_tilt, states_from_mujoco
from quadpend.sim.setup import Setup
from quadpend.sim.trajectory import Trajectory

#: what MuJoCo's warnings mean, for the message of a run that ends at one
WARNING_TEXT = {
    int(mujoco.mjtWarning.mjWARN_BADQACC): "bad accelerations",
    int(mujoco.mjtWarning.mjWARN_BADQVEL): "bad velocities",
    int(mujoco.mjtWarning.mjWARN_BADQPOS): "bad positions",
    int(mujoco.mjtWarning.mjWARN_INERTIA): "a singular inertia matrix",
    int(mujoco.mjtWarning.mjWARN_BADCTRL): "bad controls",
}
#: the shortest run of physics steps with constant inputs that one ``mujoco.rollout`` call takes (shorter
#: runs, e.g. under turbulence that changes every step, are stepped in a Python loop: cheaper there)
ROLLOUT_MIN_STEPS = 4
#: one control period of an :class:`Episode` (:meth:`Episode.begin`): a generator that yields each run of
#: physics steps ``(n, stop)`` to be stepped and is sent back None or the first step MuJoCo warned on
Period = Generator[tuple[int, int], int | None, None]


def signature(model: mujoco.MjModel) -> tuple[int, ...]:
    """What episodes must share to be stepped in one rollout call: the sizes of MuJoCo's state, inputs
    and sensors (their models may differ in values: mass, gains, a rotor fault's private copy)."""
    full = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
    inputs = int(mujoco.mjtState.mjSTATE_CTRL) | int(mujoco.mjtState.mjSTATE_XFRC_APPLIED)
    return (
        mujoco.mj_stateSize(model, full),
        mujoco.mj_stateSize(model, inputs),
        model.nsensordata,
        model.nq,
        model.nv,
        model.na,
        model.nu,
        model.nbody,
    )


class Episode:
    """One closed-loop run, one control period at a time: what :func:`run` does, and what a
    Gymnasium environment steps (the same code path).

    Per control instant ``k``: :meth:`observe` checks the true state (non-finite, beyond a
    ``termination.max_abs`` bound: the run ends) and returns the sensors' :class:`Measurement` and
    the reference (both read-only, recorded as handed over); :meth:`apply` takes the command (4,) N,
    passes it through the latency queue and the thrust band, holds it over the physics steps with
    the disturbances evaluated per physics step, and checks MuJoCo's accelerations and the
    pendulum's tilt. :attr:`status` is ``ok`` while the run goes on; :meth:`trajectory` gives the
    arrays of what was simulated.
    """

    def __init__(self, setup: Setup):
        self.setup = setup
        scn, plant = setup.scenario, setup.plant
        self.K, self.spc = setup.n_ctrl, setup.steps_per_ctrl
        T = self.K * self.spc + 1  # the true state at every physics step
        nq, nv = plant.model.nq, plant.model.nv
        ny, nx, nu = len(setup.sensors.names), STATES.size, INPUTS.size
        self.nx, self.nu = nx, nu
        # MuJoCo's full physics state (time, qpos, qvel, act, ...) of every physics step: a run of steps
        # with constant inputs is stepped in C by one mujoco.rollout call that writes these rows
        self._spec_full = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
        self.full = np.empty((T, mujoco.mj_stateSize(plant.model, self._spec_full)))
        self._q = slice(1, 1 + nq)  # qpos and qvel columns (after time: mjSTATE_TIME is the first bit)
        self._v = slice(1 + nq, 1 + nq + nv)
        # a rollout's inputs per step: the rotor commands and the applied wrench
        self._spec_in = int(mujoco.mjtState.mjSTATE_CTRL) | int(mujoco.mjtState.mjSTATE_XFRC_APPLIED)
        self._inputs = np.empty((1, self.spc, mujoco.mj_stateSize(plant.model, self._spec_in)))
        self._rollout = mj_rollout.Rollout(nthread=0)  # in this thread, no pool
        self._signature = signature(plant.model)  # (what a BatchPhysics groups episodes by)
        self._acc_known_finite = False  # the last run of steps' accelerations are known finite (see _period)
        self._warnings = plant.data.warning.number  # a live view of MuJoCo's warning counters
        # the MJCF's sensors per physics step: row n + 1 holds what MuJoCo computed when it stepped from
        # state n (its position stage), so the z component of the pendulum's axis there is the cosine of
        # state n's tilt, for the fall check at every step
        self._sensors = np.empty((T, plant.model.nsensordata))
        self._cos_tilt_col = int(plant.model.sensor("pendulum_axis_W").adr[0]) + 2
        # the force each thrust actuator applied over a step (MuJoCo's, after lag and clamp, before the gear)
        self._force_cols = np.array(
            [
                int(plant.model.sensor(f"{a}_force").adr[0])
                for a in (plant.model.actuator(int(i)).name for i in plant._act)
            ]
        )
        # thrust made per newton of actuator force at every physics step (only a rotor fault changes it)
        self._gain = np.empty((T, INPUTS.size)) if setup.faults.actuator else None
        self.force, self.torque = np.zeros((T, 3)), np.zeros((T, 3))
        self.Y, self.valid = np.full((self.K, ny), np.nan), np.zeros((self.K, ny), bool)
        self.x_ref, self.x_hat = np.full((self.K, nx), np.nan), np.full((self.K, nx), np.nan)
        self.u_cmd, self.u_app = np.full((self.K, nu), np.nan), np.full((self.K, nu), np.nan)
        self.thrust, self.compute = np.full((self.K, nu), np.nan), np.full(self.K, np.nan)
        self.infos: list[dict] = []
        # the feed-forward is the hover thrust of the controllers' (nominal) model; the truth plant
        # may be heavier or lighter (model mismatch), and its rotors have their own limits
        self.hover = setup.params.hover_thrust_N
        self.lo, self.hi = setup.context.u_lower_N, setup.context.u_upper_N
        self.thrust_lim_N = (plant.params.thrust_min_N, plant.params.thrust_max_N)
        self.rotor_gain = np.asarray(plant.params.rotor_thrust_gain, float)
        # the limits a command meets: the band, and within it the rotors' own range (under model
        # mismatch it may be narrower); the metrics count a rotor on either as saturated
        lo_r, hi_r = self.thrust_lim_N[0] - self.hover, self.thrust_lim_N[1] - self.hover
        self.lo_eff = np.where(lo_r > self.lo + 1e-9, lo_r, self.lo)  # (not for a rounding difference)
        self.hi_eff = np.where(hi_r < self.hi - 1e-9, hi_r, self.hi)
        # can a command within the band leave the rotors' range? (if not, apply() skips that check)
        self._rotors_narrower = bool(np.any(self.lo < lo_r - 1e-10) or np.any(self.hi > hi_r + 1e-10))
        self.cos_fall = math.cos(math.radians(scn.termination.max_pendulum_angle_deg))
        self.bounds = [(STATES.index(n), b) for n, b in scn.termination.max_abs.items()]
        self._ctrl_dt_s = scn.timing.ctrl_dt_s
        self.dt_s = plant.dt_s  # the physics step, s
        self.reset()

    def reset(self) -> None:
        """Back to t = 0: plant, sensors (their random stream continues), disturbances, latency queue."""
        setup, plant = self.setup, self.setup.plant
        self.latency = deque([setup.u_initial_N.copy() for _ in range(setup.scenario.timing.latency_steps)])
        self._u_last = setup.u_initial_N.copy()  # the deviation applied last (a longer queue repeats it)
        self._F = self._Tq = np.zeros(3)
        self._change = 0  # next physics step at which the wrench may change
        plant.reset(setup.x0, self.hover + setup.u_initial_N)
        setup.sensors.reset()
        setup.disturbances.reset()
        setup.faults.reset()
        if setup.faults.actuator:
            plant.set_thrust_gain(np.ones(INPUTS.size))
        mujoco.mj_getState(plant.model, plant.data, self.full[0], self._spec_full)
        # (n, state values, cos tilt) of physics step n (see _last_state)
        self._last: tuple[int, list[float], float] | None = None
        self.k, self.n_rec = 0, 1
        self._warned = np.zeros(0, int)  # the warnings MuJoCo raised at the step a diverging run ended on
        self.status, self.message = "ok", ""
        self.infos = []
        self.wall_s = 0.0

    @property
    def t_s(self) -> float:
        """The current control instant, s."""
        return self.k * self._ctrl_dt_s

    @property
    def done(self) -> bool:
        """The run has ended (a status other than ``ok``, or all ``n_ctrl`` periods simulated)."""
        return self.status != "ok" or self.k >= self.K

    def end(self, status: str, message: str) -> None:
        """End the run with ``status`` (``error``, ``interrupted``, ...) unless it has ended already."""
        if self.status == "ok":
            self.status, self.message = status, message

    def observe(self):
        """(Measurement, ReferenceSample) at the current control instant, or None when the run ends
        here (the true state is non-finite or beyond a bound)."""
        setup, k = self.setup, self.k
        t = k * self._ctrl_dt_s
        vals = self._last_state()[0]
        if not all(map(math.isfinite, vals)):
            self.end("diverged", f"non-finite state at t = {self._t(self.n_rec - 1)} s")
            return None
        if self.bounds and self._beyond_bounds(vals):
            return None
        meas = setup.faults.sense(k, setup.sensors.measure(t, np.array(vals)))
        ref = setup.reference.at(t)
        # recorded before the controller sees them, and handed over read-only: a controller that
        # writes into its inputs gets an error instead of silently changing the record
        self.Y[k], self.valid[k], self.x_ref[k] = meas.y, meas.valid, ref.x_ref
        meas.y.flags.writeable = meas.valid.flags.writeable = ref.x_ref.flags.writeable = False
        return meas, ref

    def state(self) -> np.ndarray:
        """The true 16-state at the last physics step kept, the trajectory's last row (a fresh array;
        bit for bit what :meth:`Plant.state` reads from MuJoCo, which the runner puts back there
        whenever a run ends inside a period)."""
        return np.array(self._last_state()[0])

    def _last_state(self) -> tuple[list[float], float]:
        """(the 16 state values, the cosine of the pendulum's tilt) at physics step ``n_rec - 1``, the
        last one kept: computed once per step (the fall check of a period and the next instant's
        observation share it)."""
        n = self.n_rec - 1
        if self._last is None or self._last[0] != n:
            row = self.full[n].tolist()
            self._last = (n, *self.setup.plant.map.state_and_cos_tilt(row[self._q], row[self._v]))
        return self._last[1:]

    def apply(
        self,
        u: np.ndarray,
        info: dict | None = None,
        x_hat: np.ndarray | None = None,
        compute_s: float = float("nan"),
        delay_steps: int = 0,
    ) -> None:
        """Send command ``u`` (4,) N (deviation from hover) at the current instant and simulate one
        control period; ``info``/``x_hat``/``compute_s`` are recorded with it. ``delay_steps``: the
        command reaches the latency queue's output that many physics steps into the period (at most
        the period; the previous command is held until then: a measured compute time). (:meth:`begin`
        and :meth:`step_period`: a :class:`~quadpend.sim.batch.BatchPhysics` steps many episodes'
        periods in one call instead.)"""
        period = self.begin(u, info, x_hat, compute_s, delay_steps)
        if period is not None:
            self.step_period(period)

    def begin(
        self,
        u: np.ndarray,
        info: dict | None = None,
        x_hat: np.ndarray | None = None,
        compute_s: float = float("nan"),
        delay_steps: int = 0,
    ) -> Period | None:
        """The command half of :meth:`apply`: check and record ``u`` (4,) N; return the control period as a
        :data:`Period` whose physics the caller steps (None: the run ended here, at a non-finite command)."""
        k = self.k
        u = np.array(u, float)  # a copy: the latency queue must not follow a controller that reuses its buffer
        if not all(map(math.isfinite, u.ravel().tolist())):  # (plain floats: cheaper than numpy's here)
            self.end("error", f"controller returned a non-finite command at t = {self.t_s:.2f} s")
            return None
        self.compute[k] = compute_s
        self.u_cmd[k] = u
        if x_hat is not None:
            self.x_hat[k] = x_hat
        self.infos.append(_snapshot(info))
        return self._period(k, u, max(0, min(int(delay_steps), self.spc)))

    def step_period(self, period: Period) -> None:
        """Step a period's physics here, one run of steps at a time on this episode's own MjData
        (:meth:`_advance`); an exception raised there ends the episode as the period's own would."""
        try:
            seg = next(period)
            while True:
                try:
                    bad = self._advance(*seg)
                except BaseException as e:  # into the period: it ends the episode, then re-raises
                    period.throw(e)
                    raise
                seg = period.send(bad)
        except StopIteration:
            pass

    def _period(self, k: int, u: np.ndarray, delay: int = 0) -> Period:
        """Control period ``k`` with command ``u``: yields each run of physics steps ``(n, stop)`` to be
        stepped (with the inputs set in MuJoCo's data, ``full[n]`` its state) and is sent back None or the
        first step MuJoCo warned on (:meth:`_advance`'s contract); then the checks at the period's end."""
        try:
            ended = yield from (self._simulate(k, u, delay) if delay else self._simulate(k, u))
        except BaseException as e:  # an interrupt (or a bug) inside the period: the run ends at the last
            self._cut(self.n_rec - 1)  # state kept, MuJoCo back there, this period's record dropped
            del self.infos[k:]
            self.end(
                "interrupted" if isinstance(e, KeyboardInterrupt) else "error",
                f"interrupted at t = {self.t_s:.2f} s"
                if isinstance(e, KeyboardInterrupt)
                else f"{type(e).__name__} while simulating t = {self.t_s:.2f} s: {e}",
            )
            raise
        if ended:
            return
        spc = self.spc
        n0 = k * spc
        end = n0 + spc
        plant = self.setup.plant
        self.n_rec = (k + 1) * spc + 1
        self.k = k + 1
        if not self._acc_known_finite and not all(map(math.isfinite, plant.data.qacc.tolist())):
            self.end("diverged", f"MuJoCo's accelerations are not finite at t = {self._t(end)} s")
        elif (
            self._sensors[n0 + 1 : end + 1, self._cos_tilt_col].min() < self.cos_fall  # states n0 .. end-1
            or not self._last_state()[1] >= self.cos_fall
        ):  # and the last one
            # the run ends at the first physics step of this period past the limit
            past = np.flatnonzero(~(pendulum_cos_tilt(plant.map, self.full[n0 : end + 1, self._q]) >= self.cos_fall))
            first = n0 + int(past[0]) if past.size else end
            self._cut(first)
            self.end(
                "fell",
                f"pendulum beyond {self.setup.scenario.termination.max_pendulum_angle_deg:g} deg "
                f"at t = {self._t(first)} s",
            )
        if self.bounds and self.status == "ok" and self.k >= self.K:  # the last period's: no instant follows
            self._beyond_bounds(self._last_state()[0])

    def _simulate(self, k: int, u: np.ndarray, delay: int = 0) -> Generator[tuple[int, int], int | None, bool]:
        """Control period ``k`` with command ``u``: latency queue, band, rotor limits and faults, then
        its physics steps, yielded as runs ``(n, stop)`` (see :meth:`_period`). Returns True when the run
        ended inside it (at a MuJoCo warning, or a disturbance or fault whose next change is not after
        the current step: it would loop there for ever). ``delay`` (0..spc physics steps): the input the
        queue gives out takes over only then; the one applied before holds until then."""
        spc = self.spc
        faults = self.setup.faults
        if faults.timing:  # a latency step: the queue grows (repeating the last command) or drops the oldest
            steps = faults.latency(k, self.setup.scenario.timing.latency_steps)
            while len(self.latency) > steps:
                self.latency.popleft()
            while len(self.latency) < steps:
                self.latency.appendleft(self._u_last.copy())
        latency = self.latency
        latency.append(u)
        # the band, then the rotors' own limits (the truth plant's; MuJoCo would clamp silently)
        ua = np.minimum(np.maximum(latency.popleft(), self.lo), self.hi)
        thrust = self.hover + ua
        tmin, tmax = self.thrust_lim_N
        if self._rotors_narrower and (thrust.min() < tmin - 1e-9 or thrust.max() > tmax + 1e-9):
            thrust = np.clip(thrust, tmin, tmax)  # only under model mismatch (not for rounding)
            ua = thrust - self.hover
        prev = self._u_last
        self._u_last = ua
        self.u_app[k] = ua
        plant = self.setup.plant
        dist, force, torque = self.setup.disturbances, self.force, self.torque
        disturbed, F, Tq, change = dist.active, self._F, self._Tq, self._change
        if disturbed:  # a live view: the vehicle's velocity, world frame, m/s (for the wind's airspeed)
            v_W = plant.data.qvel[plant.map.v_lin_W]
        faulty, n0 = bool(faults.actuator), k * spc
        end = fault_change = n0 + spc
        switch = end
        if delay:  # the previous input holds for `delay` physics steps (this one is recorded as applied)
            switch = n0 + delay
            ua_new, thrust_new, ua = ua, thrust, prev
            thrust = self.hover + prev
        if faulty:  # what the rotors make from this command (a rotor fault acts per physics step)
            ctrl, gain, self.thrust[k] = faults.actuation(n0, thrust, plant.thrust_now_N())
            plant.set_thrust_gain(gain)
            plant.set_thrust(ctrl)
            fault_change = faults.next_change(n0)
            gain_now, gains = plant.thrust_gain, self._gain
        else:
            self.thrust[k] = thrust * self.rotor_gain
            plant.set_thrust(thrust)
        # physics steps k*spc .. (k+1)*spc - 1, in runs over which the inputs are constant: disturbances
        # and faults are evaluated per physics step (integer counter, never per record sample) and the
        # true state is kept at every step, so neither the physics nor the metrics depend on the
        # recording rate (the recorder decimates)
        n = n0
        while n < end:
            if n == switch:  # (a delayed command takes over)
                ua, thrust, switch = ua_new, thrust_new, end
                if faulty:
                    ctrl, gain, self.thrust[k] = faults.actuation(n, thrust, plant.thrust_now_N())
                    plant.set_thrust(ctrl)
                    plant.set_thrust_gain(gain)
                    fault_change = faults.next_change(n)
                    gain_now = plant.thrust_gain
                else:
                    self.thrust[k] = thrust * self.rotor_gain
                    plant.set_thrust(thrust)
            if disturbed and n >= change:
                F, Tq, change = dist.segment(n, v_W)
                plant.set_wrench(F, Tq)
            if faulty and n >= fault_change:
                ctrl, gain, _ = faults.actuation(n, self.hover + ua, plant.thrust_now_N())
                plant.set_thrust(ctrl)
                plant.set_thrust_gain(gain)
                fault_change = faults.next_change(n)
                gain_now = plant.thrust_gain
            if (disturbed and change <= n) or fault_change <= n:  # a next change not after this step
                self._F, self._Tq, self._change = F, Tq, change  # would never advance: end the run here
                self.k = k + 1
                self._cut(n)
                who = "a disturbance" if disturbed and change <= n else "a fault"
                nxt = change if disturbed and change <= n else fault_change
                self.end(
                    "error",
                    f"{who} gave its next change at physics step {nxt}, not after step {n} (t = {self._t(n)} s)",
                )
                return True
            stop = min(switch, change, fault_change) if disturbed else min(switch, fault_change)
            if disturbed:
                force[n:stop], torque[n:stop] = F, Tq
            if faulty:
                assert gains is not None  # allocated for a run with actuator faults
                gains[n:stop] = gain_now
            bad = yield n, stop  # stepped by the caller: _advance here, or a BatchPhysics with others
            if bad is not None:  # the run ends at the physics step MuJoCo warned on (its state is the last)
                self._F, self._Tq, self._change = F, Tq, change
                self.k = k + 1
                self._cut(bad)
                self.end("diverged", f"MuJoCo reported {self._warning_text()} at t = {self._t(bad)} s")
                return True
            n = stop
        self._F, self._Tq, self._change = F, Tq, change
        return False

    def _beyond_bounds(self, x: Sequence[float]) -> bool:
        """Whether the true state ``x`` (16,) at the last physics step is beyond a ``termination.max_abs``
        bound; if so the run ends at the first physics step beyond one, searched back over the last
        control period."""
        out = [STATES.names[i] for i, b in self.bounds if abs(x[i]) > b]
        if not out:
            return False
        first = self.n_rec - 1
        if self.k:
            lo = first - self.spc + 1
            X = states_from_mujoco(
                self.setup.plant.map, self.full[lo : first + 1, self._q], self.full[lo : first + 1, self._v]
            )
            beyond = np.flatnonzero(np.any([np.abs(X[:, i]) > b for i, b in self.bounds], axis=0))
            first = lo + int(beyond[0]) if beyond.size else first
            name = next(STATES.names[i] for i, b in self.bounds if abs(X[first - lo, i]) > b)
        else:
            name = out[0]
        self._cut(first)
        self.end("diverged", f"{name} beyond its bound at t = {self._t(first)} s")
        return True

    def _cut(self, n: int) -> None:
        """End the trajectory at physics step ``n`` and put MuJoCo back at that state (positions and
        kinematics; what the plant reports, renders and a Gymnasium step returns), not at the end of
        the period the physics ran on to."""
        self.n_rec = n + 1
        model, data = self.setup.plant.model, self.setup.plant.data
        mujoco.mj_setState(model, data, self.full[n], self._spec_full)
        mujoco.mj_kinematics(model, data)

    @property
    def t_end_s(self) -> float:
        """The time of the last state simulated, s (a run that ended inside a period ends there)."""
        return round((self.n_rec - 1) * self.setup.plant.dt_s, 9)

    def _t(self, n: int) -> str:
        """The start time of physics step ``n``, s, for a message (to the physics step's precision)."""
        return f"{round(n * self.setup.plant.dt_s, 6):g}"

    def _warning_text(self) -> str:
        """What MuJoCo warned of at the step the run ended on."""
        names = [WARNING_TEXT.get(int(i), f"warning {i}") for i in self._warned]
        return " and ".join(names) or "a warning"

    def _advance(self, n: int, stop: int) -> int | None:
        """Physics steps ``n .. stop-1`` with the inputs now set in MuJoCo's data (``full[n]`` is its
        state): one rollout call in C for a run of at least ``ROLLOUT_MIN_STEPS`` steps, else a loop of
        ``mj_step`` (bit-identical: both take the same ``mj_step`` calls from the same state). Returns
        None, or the first step MuJoCo warned on (bad accelerations, velocities or positions of the
        state it starts from): the run ends at that state; the rows after it are not kept."""
        self._acc_known_finite = False  # (MuJoCo's data holds them: a BatchPhysics may know without it)
        model, data, full, spec = self.setup.plant.model, self.setup.plant.data, self.full, self._spec_full
        get_state, mj_step, warnings, sensors = mujoco.mj_getState, mujoco.mj_step, self._warnings, self._sensors
        if stop - n >= ROLLOUT_MIN_STEPS:
            inputs = self._inputs[:, : stop - n]
            get_state(model, data, inputs[0, 0], self._spec_in)
            inputs[0, 1:] = inputs[0, 0]
            self._rollout.rollout(
                [model],
                [data],
                full[n : n + 1],
                inputs,
                control_spec=self._spec_in,
                skip_checks=True,
                nstep=stop - n,
                state=full[None, n + 1 : stop + 1],
                sensordata=sensors[None, n + 1 : stop + 1],
            )
        else:
            for i in range(n, stop):
                mj_step(model, data)
                get_state(model, data, full[i + 1], spec)
                sensors[i + 1] = data.sensordata
        if not any(warnings.tolist()):
            return None
        # a warning in this run of steps (a rollout stops at one and repeats its last state): again from
        # its start, one step at a time, to find the step (rare: the run ends there)
        mujoco.mj_setState(model, data, full[n], spec)
        for i in range(n, stop):  # (counters not zeroed: MuJoCo prints a warning only the first time it counts it)
            seen = warnings.copy()
            mj_step(model, data)
            get_state(model, data, full[i + 1], spec)
            sensors[i + 1] = data.sensordata
            if (warnings > seen).any():  # MuJoCo checks the state and its accelerations at the start of a step
                self._warned = np.flatnonzero(warnings > seen)
                return i
        return None

    def _thrust_made(self, n_rec: int) -> np.ndarray:
        """(n_rec, 4) the thrust each rotor made over the physics step from each sample to the next, N:
        MuJoCo's actuator force then (after the motor lag and the rotors' range) times the rotor's gain
        (its own and a fault's); the last sample, which no step follows, holds the one before (a run
        of no step: the thrust it started with)."""
        plant = self.setup.plant
        out = np.empty((n_rec, self.nu))
        gain = self._gain[: n_rec - 1] if self._gain is not None else plant.thrust_gain
        out[: n_rec - 1] = self._sensors[1:n_rec][:, self._force_cols] * gain
        if n_rec > 1:
            out[-1] = out[-2]
        else:
            lo, hi = plant.model.actuator_ctrlrange[plant._act].T
            out[0] = np.clip(self.hover + self.setup.u_initial_N, lo, hi) * plant.thrust_gain
        return out

    def trajectory(self) -> Trajectory:
        """The arrays of what was simulated so far (physics steps ``0..n_rec-1``, control steps ``0..k-1``)."""
        setup, plant, scn = self.setup, self.setup.plant, self.setup.scenario
        n_rec, k_done = self.n_rec, self.k
        qpos = np.ascontiguousarray(self.full[:n_rec, self._q])
        qvel = np.ascontiguousarray(self.full[:n_rec, self._v])
        sl = slice(0, k_done)
        info, bad = _stack_info(self.infos[:k_done], k_done)
        status, message = self.status, self.message
        if bad and status == "ok":
            status, message = "error", bad
        dt_ctrl = scn.timing.ctrl_dt_s
        return Trajectory(
            name=scn.name,
            ctrl_dt_s=dt_ctrl,
            steps_per_record=setup.steps_per_record,
            pendulum_length_m=plant.params.pendulum_length_m,
            u_lower_N=self.lo_eff,
            u_upper_N=self.hi_eff,
            t_s=np.arange(n_rec) * plant.dt_s,
            x_true=states_from_mujoco(plant.map, qpos, qvel),
            qpos=qpos,
            qvel=qvel,
            force_W=self.force[:n_rec],
            torque_W=self.torque[:n_rec],
            tc_s=np.arange(k_done) * dt_ctrl,
            meas_names=setup.sensors.names,
            y=self.Y[sl],
            valid=self.valid[sl],
            x_ref=self.x_ref[sl],
            x_hat=self.x_hat[sl],
            u_cmd_N=self.u_cmd[sl],
            u_applied_N=self.u_app[sl],
            thrust_cmd_N=self.thrust[sl],
            thrust_N=self._thrust_made(n_rec),
            hover_thrust_N=float(self.hover),
            compute_s=self.compute[sl],
            info=info,
            diagnostics=declared_diagnostics(setup.controller),
            coordinates={"p_W": plant.map.q_pos_W, "q_WB": plant.map.q_quat_WB, "q_BP": plant.map.q_quat_BP},
            events=[e for e in setup.faults.events if e.t_s < (n_rec - 1) * plant.dt_s - 1e-12],  # those that acted
            status=status,
            message=message,
            wall_s=self.wall_s,
        )


def run(setup: Setup, progress=None) -> Trajectory:
    """Run the closed loop. Never raises for a failing run: the status says what happened
    (``ok``, ``fell``, ``diverged``, ``error``, ``interrupted``) and the arrays hold what was simulated.

    Args:
        progress: optional callable ``progress(k, n_ctrl)`` called after each control step.
    """
    ep = Episode(setup)
    ctrl = setup.controller
    try:
        ctrl.reset()
    except Exception as e:  # noqa: BLE001 - the run ends before its first step, with its status
        ep.end("error", f"controller reset() raised {type(e).__name__}: {e}")
    nu, nx = ep.nu, ep.nx
    perf = time.perf_counter
    wall0 = perf()
    try:
        while not ep.done:
            obs = ep.observe()
            if obs is None:
                break
            c0 = perf()
            try:
                cmd = ctrl.step(*obs)
                u, info, xh = unpack_command(cmd, nu, nx)
                delay = _delay_steps(cmd, ep.dt_s)
            except Exception as e:  # noqa: BLE001 - a controller bug ends the run, and the run keeps its data
                ep.end("error", f"controller raised {type(e).__name__} at t = {ep.t_s:.2f} s: {e}")
                break
            try:
                ep.apply(u, info, xh, perf() - c0, delay)
            except Exception:  # noqa: BLE001 - a bug inside the period (a disturbance, a fault model): the
                break  # episode has ended with status error and its message; the run keeps its data
            if progress is not None:
                progress(ep.k, ep.K)
    except KeyboardInterrupt:
        ep.end("interrupted", f"interrupted at t = {ep.t_s:.2f} s")
        ep._cut(ep.n_rec - 1)  # MuJoCo back at the last state kept (an interrupt may land inside a period)
    ep.wall_s = perf() - wall0
    return ep.trajectory()


def _delay_steps(cmd, dt_s: float) -> int:
    """Whole physics steps of a command's ``delay_s`` (rounded up; 0 when it has none)."""
    d = getattr(cmd, "delay_s", 0.0)
    if not d:
        return 0
    if not (isinstance(d, (int, float)) and math.isfinite(d) and d >= 0):
        raise ControllerOutputError(f"Command.delay_s must be a number of seconds >= 0, got {d!r}")
    return math.ceil(d / dt_s - 1e-9)


class ControllerOutputError(TypeError):
    """A controller's ``step`` returned something that is not a valid :class:`Command`."""


def unpack_command(cmd, nu: int, nx: int) -> tuple[np.ndarray, dict, np.ndarray | None]:
    """(u_N (nu,), info, x_hat (nx,) or None) of a controller's :class:`Command`, checked as the
    runner checks it (shapes, real numbers, a dict of diagnostics); ControllerOutputError says what
    is wrong."""
    try:
        u, info, xh = cmd.u_N, cmd.info, cmd.x_hat
    except AttributeError:
        raise ControllerOutputError(f"step() returned {type(cmd).__name__}, not a quadpend Command") from None
    u = _real(u, "Command.u_N")
    if u.shape != (nu,):
        raise ControllerOutputError(f"Command.u_N has shape {u.shape}, expected ({nu},)")
    if not isinstance(info, dict):
        raise ControllerOutputError(f"Command.info is a {type(info).__name__}, expected a dict")
    if xh is not None:
        xh = _real(xh, "Command.x_hat")
        if xh.shape != (nx,):
            raise ControllerOutputError(f"Command.x_hat has shape {xh.shape}, expected ({nx},)")
    return u, info, xh


def _real(a, what: str) -> np.ndarray:
    """``a`` as floats; a complex or boolean array is refused (numpy would drop an imaginary part, or
    take True for 1 N)."""
    a = np.asarray(a)
    if a.dtype.kind in "bc":
        raise ControllerOutputError(
            f"{what} must be real numbers, got {'booleans' if a.dtype.kind == 'b' else 'complex numbers'}"
        )
    return a.astype(float, copy=False)


def _snapshot(info: dict | None) -> dict:
    """What a step's diagnostics were when it returned them: a controller may reuse its dict, its
    arrays or a list of them from step to step (kept by reference, every step would read as the last).
    A value numpy cannot read as numbers is kept as it is (the trajectory names it as malformed)."""
    if not info:
        return {}
    out: dict = {}  # (a controller may use any key: _stack_info names a bad one)
    for k, v in info.items():
        if v is None or isinstance(v, (float, int)):
            out[k] = v
        else:
            try:
                out[k] = np.array(v, dtype=float)  # a copy of whatever holds the values
            except (TypeError, ValueError):
                out[k] = v
    return out


def _stack_info(infos: list[dict], K: int) -> tuple[dict[str, np.ndarray], str]:
    """The diagnostics as (K,) or (K, m) arrays (NaN where a step did not report one), and a message
    naming the first malformed one (not a number, or its shape changed), which is left out."""
    keys = {k for d in infos for k in d}
    out, bad = {}, ""
    for key in sorted(keys, key=str):
        problem = diagnostic_key_problem(key)
        if problem:  # it would become an entity path (or take the runner's own)
            bad = bad or f"controller {problem}; it was left out"
            continue
        vals = [d.get(key) for d in infos]
        try:
            arrs = [None if v is None else np.asarray(v, float) for v in vals]
            shape = next(a.shape for a in arrs if a is not None)
            if len(shape) > 1 or any(a is not None and a.shape != shape for a in arrs):
                raise ValueError(f"its shape changed or is not 0-D/1-D (first {shape})")
        except (TypeError, ValueError) as e:
            bad = bad or f"controller diagnostic {key!r} is malformed ({e}); it was left out"
            continue
        arr = np.full((K, *shape), np.nan)
        for i, a in enumerate(arrs):
            if a is not None:
                arr[i] = a
        out[key] = arr
    return out, bad
