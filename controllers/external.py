"""``external``: a controller in another process (any language), closed in the loop over the lockstep
bridge (protocol: :mod:`quadpend.core.wire`, spec: docs/explanation/bridge-protocol.md).

The controller process listens (``address``, loopback by default) and the simulator connects to it:
one controller process serves any number of simulators (every worker of a sweep) and any number of
episodes on each connection (a RESET frame starts each). Per control instant the simulator sends a
MEASUREMENT and waits for the COMMAND: the physics does not advance until it arrives, so a run is
as deterministic as with an in-process controller, whatever the wall time.

Every wait is bounded (``timeout_s``); a controller that is not there, stops answering, goes away or
breaks the protocol (a frame that is short, oversized, of another version or type, a step answered
out of order, a non-finite command) raises :class:`BridgeError` with one line, which ends the run
with status ``error`` and keeps what was simulated. The connection is then closed; the next episode
connects again.
"""

from __future__ import annotations

import math
import socket
import time
import weakref
from typing import Literal

import numpy as np
from pydantic import Field, PositiveFloat, StrictBool, model_validator

from quadpend.controllers.config import ControllerConfig
from quadpend.controllers.design.context import DesignContext
from quadpend.controllers.registry import register
from quadpend.core import wire
from quadpend.core.interface import Command, Measurement, ReferenceSample, diagnostic_key_problem
from quadpend.core.layout import INPUTS, STATES

#: the names of the reference extras on a circle (quadpend.plant.references): NaN before it starts
CIRCLE_EXTRAS = ("radius_m", "omega_radps", "theta_rad")
MAX_TIMEOUT_S = 3600.0


class BridgeError(RuntimeError):
    """The external controller is not there, did not answer in time, went away or broke the protocol."""


class ExternalConfig(ControllerConfig):
    """A controller in another process, reached over the lockstep bridge (it listens, quadpend connects)."""

    type: Literal["external"] = "external"
    address: str = Field(
        f"{wire.DEFAULT_HOST}:{wire.DEFAULT_PORT}",
        description="HOST:PORT where the controller listens (loopback unless allow_remote)",
    )
    timeout_s: PositiveFloat = Field(
        5.0, le=MAX_TIMEOUT_S, description="the longest wait for any answer, s (also for the controller to be there)"
    )
    allow_remote: StrictBool = Field(
        False,
        description="allow a host that is not loopback: the bridge has no authentication or encryption, "
        "so anyone who can reach that port drives the run and sees the scenario",
    )
    realtime: StrictBool = Field(
        False,
        description="pace the loop at real time: each measurement is sent no earlier than its simulated time "
        "after the episode began (wall clock), for a controller that runs on its own clock; still lockstep "
        "(a slow controller slows the run, it never changes it)",
    )
    measured_latency: StrictBool = Field(
        False,
        description="processor in the loop: each command takes effect after its measured turnaround (wall time "
        "from sending the measurement to reading the command), rounded up to whole physics steps, at most one "
        "control period (the previous command holds until then); the run then depends on wall time",
    )
    send_model: StrictBool = Field(
        True, description="send the discrete design model A, B (16 states, 20 with the motor lag) in the handshake"
    )

    @model_validator(mode="after")
    def _address(self):
        wire.parse_address(self.address, self.allow_remote)
        return self


class _Link:
    """The connection an :class:`ExternalController` holds (apart from it, so that a finalizer can say
    END and close it when the controller is dropped or the interpreter exits)."""

    def __init__(self):
        self.ch: wire.Channel | None = None

    def close(self, say_end: bool = True) -> None:
        ch, self.ch = self.ch, None
        if ch is None:
            return
        if say_end:
            try:
                ch.timeout_s = min(ch.timeout_s, 1.0)
                ch.send(wire.frame(wire.END))
            except wire.ProtocolError:
                pass
        ch.close()


class ExternalController:
    """The simulator's end of the bridge: connects on the first :meth:`reset`, sends one RESET per
    episode and one MEASUREMENT per control instant, and returns the COMMAND it gets back."""

    def __init__(self, cfg: ExternalConfig, hello: wire.Hello):
        self.cfg = cfg
        self.hello = hello
        self.host, self.port = wire.parse_address(cfg.address, cfg.allow_remote)
        self.peer = f"controller at {self.host}:{self.port}"
        self.welcome: wire.Welcome | None = None
        self.episode = -1
        self.k = 0
        self._link = _Link()
        self._finalizer = weakref.finalize(self, self._link.close)
        self._hello_bytes = wire.encode_hello(hello)
        self._extra_names = set(hello.extras)

    # ---------------------------------------------------------------------------------- connection

    def _connect(self) -> None:
        timeout = self.cfg.timeout_s
        deadline = time.monotonic() + timeout
        last = ""
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise BridgeError(
                    f"no {self.peer} within {timeout:g} s ({last or 'no answer'}); start it first, "
                    f"e.g. python -m quadpend.bridge serve --address {self.host}:{self.port} ..."
                )
            try:
                sock = socket.create_connection((self.host, self.port), timeout=min(left, 1.0))
                break
            except OSError as e:  # refused (not listening yet), unreachable, timed out: try again until the deadline
                last = e.strerror or type(e).__name__
                time.sleep(min(0.05, max(deadline - time.monotonic(), 0)))
        ch = wire.Channel(sock, timeout, self.peer)
        try:
            ch.send(self._hello_bytes)
            _, payload = ch.recv({wire.WELCOME: wire.MAX_WELCOME_BYTES}, "WELCOME")
            welcome = wire.decode_welcome(payload, self.hello.max_diagnostics)
            taken = [d for d in welcome.diagnostics if diagnostic_key_problem(d)]
            if taken:
                raise wire.ProtocolError(f"WELCOME frame: {diagnostic_key_problem(taken[0])}")
        except wire.ProtocolError as e:
            ch.close()
            raise BridgeError(str(e)) from None
        self._link.ch, self.welcome = ch, welcome
        self._cmd_limit = {wire.COMMAND: self.hello.command_bytes(welcome)}

    def _fail(self, message: str) -> BridgeError:
        """Close the connection (its state is unknown now) and the error to raise."""
        self._link.close(say_end=False)
        return BridgeError(message)

    def close(self) -> None:
        """Send END and close the connection (also done when the controller is dropped, or at exit)."""
        self._link.close()

    # ------------------------------------------------------------------------------- the interface

    def reset(self) -> None:
        if self._link.ch is None:
            self._connect()
        self.episode += 1
        self.k = 0
        self._t0 = time.monotonic()  # the wall time of the episode's t = 0 (realtime pacing)
        ch = self._link.ch
        assert ch is not None  # _connect opened it
        try:
            ch.send(wire.encode_reset(self.episode))
        except wire.ProtocolError as e:
            raise self._fail(str(e)) from None

    def step(self, meas: Measurement, ref: ReferenceSample) -> Command:
        ch = self._link.ch
        if ch is None:
            raise BridgeError(f"not connected to the {self.peer} (an earlier error closed the connection)")
        h, welcome = self.hello, self.welcome
        assert welcome is not None  # the handshake's, with the connection
        if ref.extras and not self._extra_names.issuperset(ref.extras):
            raise self._fail(f"the reference has extras {sorted(ref.extras)} the handshake did not name")
        extras = [ref.extras.get(n, math.nan) for n in h.extras]
        if self.cfg.realtime:
            wait = self._t0 + meas.t_s - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        try:
            sent = time.perf_counter()
            ch.send(wire.encode_measurement(self.episode, self.k, meas.t_s, meas.y, meas.valid, ref.x_ref, extras))
            _, payload = ch.recv(self._cmd_limit, "COMMAND")
            turnaround_s = time.perf_counter() - sent
            episode, k, u, x_hat, diag = wire.decode_command(payload, h, welcome)
        except wire.ProtocolError as e:
            raise self._fail(str(e)) from None
        if (episode, k) != (self.episode, self.k):
            raise self._fail(
                f"{self.peer} answered step {k} of episode {episode}, expected step {self.k} of episode {self.episode}"
            )
        if not wire.finite(u.tolist()):
            raise self._fail(f"{self.peer} sent a non-finite command u_N = {u.tolist()} at step {k}")
        self.k += 1
        if x_hat is not None and not np.isfinite(x_hat).any():  # all NaN: no estimate
            x_hat = None
        return Command(u, diag, x_hat, turnaround_s if self.cfg.measured_latency else 0.0)


def hello_for(cfg: ExternalConfig, ctx: DesignContext) -> wire.Hello:
    """The handshake of a scenario (its design context)."""
    A = B = np.zeros((0, 0))
    if cfg.send_model:
        model = ctx.discrete_model(coupling=True, motor_lag=ctx.motor_lag(None))
        A, B = model.A, model.B
    n_ctrl = round(ctx.duration_s / ctx.ctrl_dt_s) if ctx.ctrl_dt_s > 0 else 0
    u0 = np.zeros(INPUTS.size) if ctx.u_initial_N is None else np.asarray(ctx.u_initial_N, float)
    return wire.Hello(
        scenario=ctx.scenario_name,
        ctrl_dt_s=float(ctx.ctrl_dt_s),
        physics_dt_s=float(ctx.params.timestep_s),
        hover_thrust_N=float(ctx.params.hover_thrust_N),
        channels=tuple(ctx.channels),
        states=STATES.names,
        inputs=INPUTS.names,
        extras=CIRCLE_EXTRAS if ctx.circle is not None else (),
        u_lower_N=np.asarray(ctx.u_lower_N, float),
        u_upper_N=np.asarray(ctx.u_upper_N, float),
        u_initial_N=u0,
        latency_steps=int(ctx.latency_steps),
        n_ctrl=int(n_ctrl),
        A=A,
        B=B,
    )


@register("external", config=ExternalConfig)
def build_external(cfg: ExternalConfig, ctx: DesignContext) -> ExternalController:
    return ExternalController(cfg, hello_for(cfg, ctx))
