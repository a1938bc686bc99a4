"""Many episodes' physics in one ``mujoco.rollout`` call: :class:`BatchPhysics` steps the control
periods of several :class:`~quadpend.sim.runner.Episode` objects together, and :func:`run_many` runs
several closed loops in lockstep (the controllers one by one, the physics batched).

A batch is N episodes, not a second runner: each :class:`Episode` still checks and records its own
command, latency queue, band, disturbances, faults and end-of-period checks (:meth:`Episode.begin`
returns its period as a generator of runs of physics steps); only the stepping of those runs is
shared. Every trajectory is bit for bit the one :func:`~quadpend.sim.runner.run` gives the same setup
(tested), because the rollout takes the same ``mj_step`` calls from the same states with the same
inputs, and the one thing a rollout over shared worker ``MjData`` does not hand back per episode --
MuJoCo's warning counters -- is recovered exactly (see :meth:`BatchPhysics._finish`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from quadpend.sim import budget
from quadpend.sim.runner import ROLLOUT_MIN_STEPS, Episode, Period, signature, unpack_command
from quadpend.sim.setup import Setup
from quadpend.sim.trajectory import Trajectory


def default_threads() -> int:
    """The rollout's worker threads: one per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # (not on every platform)
        return max(1, os.cpu_count() or 1)


class BatchPhysics:
    """Steps the physics of many episodes' control periods together.

    Each round takes every pending period's next run of physics steps; the runs of at least
    ``ROLLOUT_MIN_STEPS`` steps whose episodes share a :func:`signature` and a length go to one
    ``mujoco.rollout`` call with ``nthread`` worker threads (on worker ``MjData`` of their own), the
    others are stepped as the serial runner steps them (:meth:`Episode._advance`, on the episode's own
    ``MjData``). Without disturbances or faults that change inside a period, a round is one call for
    every episode.

    Args:
        nthread: the rollout's worker threads (default: the cores this process may use; 1: in this thread).
    """

    def __init__(self, nthread: int | None = None):
        self.nthread = default_threads() if nthread is None else int(nthread)
        if self.nthread < 1:
            raise ValueError(f"nthread must be at least 1, got {nthread}")
        self._rollout = mj_rollout.Rollout(nthread=self.nthread if self.nthread > 1 else 0)
        self._workers: dict[tuple, list[mujoco.MjData]] = {}  # signature -> one MjData per worker thread
        self._buffers: dict[tuple, tuple[np.ndarray, ...]] = {}  # (signature, N, nstep) -> rollout arrays
        self.calls = 0  # rollout calls made (for tests and benchmarks)
        self._live: dict[int, Period] = {}

    def close(self) -> None:
        """Stop the worker threads."""
        if self._rollout is not None:
            self._rollout.close()
            self._rollout = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- stepping ---------------------------------------------------------------------------------
    def step(self, periods: Sequence[tuple[Episode, Period]]) -> list[BaseException | None]:
        """Step every ``(episode, period)`` to the period's end (each from :meth:`Episode.begin`).

        Returns, per period, the exception that ended it (the episode has ended with status ``error``
        and its message, as :meth:`Episode.apply` would before raising it), else None. A
        KeyboardInterrupt ends every period still pending (status ``interrupted``, MuJoCo back at the
        last state kept) and is raised.
        """
        errors: list[BaseException | None] = [None] * len(periods)
        self._live = {}  # the periods not yet at their end
        pending: list[tuple[int, Episode, Period, tuple[int, int]]] = []
        try:
            for i, (ep, period) in enumerate(periods):
                self._live[i] = period
                self._resume(pending, errors, i, ep, period, None, first=True)
            while pending:
                now, pending = pending, []
                groups: dict[tuple, list[tuple[int, Episode, Period, tuple[int, int]]]] = {}
                for item in now:
                    n, stop = item[3]
                    if stop - n >= ROLLOUT_MIN_STEPS:
                        groups.setdefault((item[1]._signature, stop - n), []).append(item)
                    else:  # a short run: stepped as the serial runner steps it (cheaper than a rollout there)
                        self._serial(pending, errors, item)
                for (sig, nstep), items in groups.items():
                    if len(items) == 1:
                        self._serial(pending, errors, items[0])
                        continue
                    bad = self._rollout_group(sig, nstep, items)
                    for item, b in zip(items, bad):
                        self._resume(pending, errors, item[0], item[1], item[2], b)
        except KeyboardInterrupt as e:
            for i, period in self._live.items():
                try:
                    period.throw(e)
                except KeyboardInterrupt:
                    pass
                except StopIteration:
                    pass
                errors[i] = e
            self._live = {}
            raise
        return errors

    def _resume(self, pending, errors, i: int, ep: Episode, period: Period, bad, first: bool = False) -> None:
        """Send a run's result into its period; queue the period's next run (or note how it ended)."""
        try:
            seg = next(period) if first else period.send(bad)
        except StopIteration:
            del self._live[i]
            return
        except KeyboardInterrupt:
            del self._live[i]  # (it ended the episode on its way out)
            raise
        except Exception as e:  # noqa: BLE001 - the period ended the episode as error (its message says why)
            del self._live[i]
            errors[i] = e
            return
        pending.append((i, ep, period, seg))

    def _serial(self, pending, errors, item) -> None:
        i, ep, period, (n, stop) = item
        try:
            bad = ep._advance(n, stop)
        except Exception as e:  # noqa: BLE001 - into the period: it ends the episode, then re-raises
            del self._live[i]
            try:
                period.throw(e)
            except Exception as raised:  # noqa: BLE001
                errors[i] = raised
            return
        self._resume(pending, errors, i, ep, period, bad)

    def _arrays(self, sig: tuple, N: int, nstep: int) -> tuple[np.ndarray, ...]:
        key = (sig, N, nstep)
        got = self._buffers.get(key)
        if got is None:
            nstate, ninput, nsens = sig[:3]
            got = (
                np.empty((N, nstate)),  # the initial states
                np.empty((N, ninput)),  # each episode's inputs (held over the run)
                np.empty((N, nstep + 1, ninput)),  # (one step more: the probe, see _rollout_group)
                np.empty((N, nstep + 1, nstate)),
                np.empty((N, nstep + 1, nsens)),
            )
            if len(self._buffers) > 64:  # (lengths vary under disturbances: keep a bounded few)
                self._buffers.clear()
            self._buffers[key] = got
        return got

    def _rollout_group(self, sig: tuple, nstep: int, items) -> list[int | None]:
        """One rollout call for runs of ``nstep`` steps of episodes sharing ``sig``; returns each run's
        result as :meth:`Episode._advance` would.

        The worker ``MjData`` that step the runs are shared, so their warning counters are not the
        episodes'. The rollout stops at a warning and repeats the state it reached for the rest of its
        steps, so it is asked for one step more than the run (the probe): a run whose probe row repeats
        its last state met a warning in one of its own steps (time advances by the physics step at
        every step otherwise); it is stepped again on the episode's own data
        (:meth:`Episode._advance`, which finds the step and keeps MuJoCo's message as the serial runner
        does). MuJoCo's warning messages are held back during the call for that reason."""
        N = len(items)
        state0, inputs0, inputs, state, sensors = self._arrays(sig, N, nstep)
        get_state = mujoco.mj_getState
        models = []
        for j, (_i, ep, _p, (n, _stop)) in enumerate(items):
            plant = ep.setup.plant
            state0[j] = ep.full[n]
            get_state(plant.model, plant.data, inputs0[j], ep._spec_in)
            models.append(plant.model)
        inputs[:] = inputs0[:, None, :]
        workers = self._workers.get(sig)
        if workers is None:
            workers = self._workers[sig] = [mujoco.MjData(models[0]) for _ in range(max(1, self.nthread))]
        handler = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(_quiet)
        try:
            self._rollout.rollout(
                models,
                workers,
                state0,
                inputs,
                control_spec=items[0][1]._spec_in,
                skip_checks=True,
                nstep=nstep + 1,
                state=state,
                sensordata=sensors,
            )
        finally:
            mujoco.set_mju_user_warning(handler)
        self.calls += 1
        warned = (state[:, nstep, 0] == state[:, nstep - 1, 0]).tolist()  # the probe repeats the last state
        finite = np.isfinite(state[:, nstep - 1]).all(axis=1).tolist()
        return [
            self._finish(item, state[j, :nstep], sensors[j, :nstep], warned[j] or not finite[j])
            for j, item in enumerate(items)
        ]

    @staticmethod
    def _finish(item, rows: np.ndarray, sens: np.ndarray, again: bool) -> int | None:
        """Keep a batched run's rows in its episode and put its own MjData at the run's last state; a
        run that met a MuJoCo warning, or whose last state is not finite, is stepped ``again`` by
        :meth:`Episode._advance` on the episode's own data, as the serial runner steps it. (A finite
        last state means finite accelerations at the last Runge-Kutta stage too: they enter the
        velocity with weight 1/6. That is what the period's own check reads, from MuJoCo's data in the
        serial runner; here it is known without it.)"""
        _i, ep, _p, (n, stop) = item
        ep.full[n + 1 : stop + 1] = rows
        ep._sensors[n + 1 : stop + 1] = sens
        if again:
            return ep._advance(n, stop)
        plant = ep.setup.plant
        mujoco.mj_setState(plant.model, plant.data, rows[-1], ep._spec_full)
        ep._acc_known_finite = True
        return None


def _quiet(message: str) -> None:
    """MuJoCo's warnings during a batched rollout: held back (a run that warns is stepped again, and warns, alone)."""


# ---- closed loops in lockstep ------------------------------------------------------------------------
def run_many(
    setups: Sequence[Setup], nthread: int | None = None, physics: BatchPhysics | None = None
) -> list[Trajectory]:
    """Run several closed loops together: per control instant every episode observes and its
    controller steps (one by one), then their periods' physics are stepped batched
    (:class:`BatchPhysics`). Each trajectory is bit for bit :func:`~quadpend.sim.runner.run` of its
    setup; statuses and messages too. ``wall_s`` is the group's wall time shared evenly.

    A KeyboardInterrupt ends every run still going as ``interrupted`` and is raised.
    """
    own = physics is None
    if physics is None:
        physics = BatchPhysics(nthread)
    eps = [Episode(s) for s in setups]
    nu, nx = (eps[0].nu, eps[0].nx) if eps else (0, 0)
    for ep in eps:
        try:
            ep.setup.controller.reset()
        except Exception as e:  # noqa: BLE001 - the run ends before its first step, with its status
            ep.end("error", f"controller reset() raised {type(e).__name__}: {e}")
    perf = time.perf_counter
    wall0 = perf()
    active = [ep for ep in eps if not ep.done]
    try:
        while active:
            periods = []
            for ep in active:
                obs = ep.observe()
                if obs is None:
                    continue
                c0 = perf()
                try:
                    u, info, xh = unpack_command(ep.setup.controller.step(*obs), nu, nx)
                except Exception as e:  # noqa: BLE001 - a controller bug ends its run, which keeps its data
                    ep.end("error", f"controller raised {type(e).__name__} at t = {ep.t_s:.2f} s: {e}")
                    continue
                period = ep.begin(u, info, xh, perf() - c0)
                if period is not None:
                    periods.append((ep, period))
            errors = physics.step(periods)  # an exception inside a period has ended its episode as error
            stopped = {id(ep) for (ep, _), e in zip(periods, errors) if e is not None}  # (as run's `break`)
            active = [ep for ep in active if not ep.done and id(ep) not in stopped]
    except KeyboardInterrupt:
        for ep in active:
            if not ep.done:
                ep.end("interrupted", f"interrupted at t = {ep.t_s:.2f} s")
                ep._cut(ep.n_rec - 1)
        raise
    finally:
        wall = (perf() - wall0) / max(1, len(eps))
        for ep in eps:
            ep.wall_s = wall
        if own:
            physics.close()
    return [ep.trajectory() for ep in eps]


def groups(setups: Sequence[Setup], max_bytes: int = budget.MAX_RUN_BYTES) -> list[list[int]]:
    """Indices of ``setups`` in groups that :func:`run_many` steps together: one :func:`signature` per
    group, and at most ``max_bytes`` of estimated memory (:func:`~quadpend.sim.budget.run_bytes`)
    held at once by a group."""
    out: dict[tuple, list[list[int]]] = {}
    used: dict[tuple, int] = {}
    for i, s in enumerate(setups):
        sig = signature(s.plant.model)
        need = budget.run_bytes(s.n_ctrl * s.steps_per_ctrl + 1, s.n_ctrl)
        if sig not in out or used[sig] + need > max_bytes:
            out.setdefault(sig, []).append([])
            used[sig] = 0
        out[sig][-1].append(i)
        used[sig] += need
    return [g for gs in out.values() for g in gs]


__all__ = ["BatchPhysics", "default_threads", "groups", "run_many", "signature"]
