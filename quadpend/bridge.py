"""The Python reference client of the lockstep bridge: a controller process that quadpend connects to.

Any quadpend controller (an object with ``reset()``/``step(meas, ref)``) can be served::

    python -m quadpend.bridge serve --controller mpc --address 127.0.0.1:4570
    quadpend run my_scenario.yaml          # whose controller is {type: external, address: 127.0.0.1:4570}

or from Python, with a factory that builds the controller from the handshake::

    from quadpend.bridge import serve
    serve(lambda hello: MyController(hello), "127.0.0.1:4570")

The server answers every connection (each in its own thread, so the workers of a sweep are served
at once) and every episode on it; the simulator connects, sends HELLO, and then RESET and a
MEASUREMENT per control instant, each answered by a COMMAND. The protocol is
:mod:`quadpend.core.wire` (spec: docs/explanation/bridge-protocol.md).

:func:`gains_text` is the LQR gain file the C client (examples/bridge_lqr.c) reads
(``quadpend analyze gains SCENARIO --out DIR``).
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import sys
import threading
from collections.abc import Callable

import numpy as np

from quadpend.core import wire
from quadpend.core.interface import Controller, Measurement, ReferenceSample, declared_diagnostics

#: how long the server waits for the simulator's next frame between two episodes, s
IDLE_TIMEOUT_S = 3600.0

Factory = Callable[[wire.Hello], Controller]


def scalar_diagnostics(controller: object) -> tuple[str, ...]:
    """The names of the scalar diagnostics a controller declares (what its COMMANDs carry)."""
    decl = declared_diagnostics(controller)
    return tuple(k for k, d in decl.items() if d.kind == "scalar")[: wire.MAX_DIAGNOSTICS]


def serve_connection(ch: wire.Channel, factory: Factory, log=None) -> int:
    """Serve one simulator on ``ch`` until its END; returns the episodes served. A protocol error, or
    a controller that raises, is sent as an ERROR frame (the simulator's run ends with it)."""
    episodes = 0
    try:
        _, payload = ch.recv({wire.HELLO: wire.MAX_HELLO_BYTES}, "HELLO")
        hello = wire.decode_hello(payload)
        try:
            ctrl = factory(hello)
        except Exception as e:  # noqa: BLE001 - a controller that cannot be built for this scenario: say so
            raise wire.ProtocolError(
                f"the controller cannot be built for {hello.scenario!r}: {type(e).__name__}: {e}"
            ) from None
        diag = scalar_diagnostics(ctrl)
        welcome = wire.Welcome(type(ctrl).__name__, True, diag)
        ch.send(wire.encode_welcome(welcome))
        limits = {wire.RESET: 4, wire.MEASUREMENT: hello.measurement_bytes(), wire.END: 0}
        extras_names = hello.extras
        nan_x = [math.nan] * len(hello.states)
        while True:
            ftype, payload = ch.recv(limits, "RESET, MEASUREMENT or END")
            if ftype == wire.END:
                return episodes
            if ftype == wire.RESET:
                try:
                    ctrl.reset()
                except Exception as e:  # noqa: BLE001 - the controller's bug: the simulator's run ends with it
                    raise wire.ProtocolError(f"the controller's reset() raised {type(e).__name__}: {e}") from None
                episodes += 1
                continue
            episode, k, t_s, y, valid, x_ref, ex = wire.decode_measurement(payload, hello)
            extras = {n: float(v) for n, v in zip(extras_names, ex.tolist()) if v == v}
            try:
                cmd = ctrl.step(Measurement(t_s, hello.channels, y, valid), ReferenceSample(t_s, x_ref, extras))
                u = np.asarray(cmd.u_N, float).reshape(len(hello.inputs))
                x_hat = nan_x if cmd.x_hat is None else np.asarray(cmd.x_hat, float).reshape(len(hello.states))
                info = cmd.info or {}
                d = [float(info[n]) if isinstance(info.get(n), (int, float)) else math.nan for n in diag]
            except Exception as e:  # noqa: BLE001 - the controller's bug: the simulator's run ends with it
                raise wire.ProtocolError(f"the controller raised {type(e).__name__} at t = {t_s:.2f} s: {e}") from None
            ch.send(wire.encode_command(episode, k, u, x_hat, d))
    except wire.ProtocolError as e:
        if log is not None:
            log(f"quadpend.bridge: {e}")
        try:
            ch.timeout_s = 1.0
            ch.send(wire.encode_error(str(e)))
        except wire.ProtocolError:
            pass
        return episodes
    finally:
        ch.close()


class Server:
    """A listening socket serving simulators with controllers from ``factory(hello)``."""

    def __init__(self, factory: Factory, address: str = "", allow_remote: bool = False, idle_timeout_s=IDLE_TIMEOUT_S):
        host, port = wire.parse_address(address or f"{wire.DEFAULT_HOST}:{wire.DEFAULT_PORT}", allow_remote)
        self.factory, self.idle_timeout_s = factory, float(idle_timeout_s)
        self.sock = socket.create_server((host, port), reuse_port=False)
        self.host, self.port = self.sock.getsockname()[:2]
        self.threads: list[threading.Thread] = []
        self.log: Callable[[str], None] | None = lambda m: print(m, file=sys.stderr, flush=True)

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    def accept(self) -> wire.Channel:
        sock, peer = self.sock.accept()
        return wire.Channel(sock, self.idle_timeout_s, f"simulator at {peer[0]}:{peer[1]}")

    def serve(self, connections: int | None = None, threaded: bool = True) -> None:
        """Serve ``connections`` simulators (None: for ever), each in its own thread (``threaded``)."""
        served = 0
        try:
            while connections is None or served < connections:
                ch = self.accept()
                served += 1
                if threaded:
                    t = threading.Thread(target=serve_connection, args=(ch, self.factory, self.log), daemon=True)
                    t.start()
                    self.threads.append(t)
                else:
                    serve_connection(ch, self.factory, self.log)
            for t in self.threads:
                t.join()
        finally:
            self.close()

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


def serve(factory: Factory, address: str = "", *, connections: int | None = None, allow_remote: bool = False) -> None:
    """Listen at ``address`` (default 127.0.0.1:4570; port 0: any free port, printed) and serve."""
    srv = Server(factory, address, allow_remote)
    print(f"quadpend.bridge: listening on {srv.address}", flush=True)
    srv.serve(connections)


def controller_factory(config, scenario: str | None = None) -> Factory:
    """A factory building ``config`` (a controller type, a ``{type: ...}`` mapping or a config) with
    :func:`quadpend.make_controller` for ``scenario`` (default: the scenario the handshake names,
    which must then be a shipped one)."""
    from quadpend.pipeline import make_controller

    def factory(hello: wire.Hello):
        return make_controller(config, scenario or hello.scenario)

    return factory


# ------------------------------------------------------------------------------------------- gains


def lqr_front(setup):
    """The LQR of a built scenario: the scenario's own when it is an LQR, else an LQR of its hover
    design (an MPC's weights), else the default LQR config. Returns (controller, config)."""
    from quadpend.controllers import registry
    from quadpend.controllers.config import HoverDesign
    from quadpend.controllers.lqr import LQRConfig, LQRController

    cfg = setup.scenario.controller
    if not isinstance(setup.controller, LQRController):
        fields = set(HoverDesign.model_fields) - {"type"}
        base = {k: getattr(cfg, k) for k in fields} if isinstance(cfg, HoverDesign) else {}
        cfg = LQRConfig(**base)
        ctrl = registry.build(registry.validate(cfg), setup.context)
    else:
        ctrl = setup.controller
    return ctrl, cfg


def gains_text(setup) -> str:
    """The gain file of a built scenario (what examples/bridge_lqr.c reads): one ``key values...``
    line each, floats with 17 significant digits (read back exactly)."""
    from quadpend.core.layout import INPUTS, STATES

    ctrl, cfg = lqr_front(setup)
    pipe = ctrl.front.pipeline
    K = ctrl.gain.K
    sat = "none" if ctrl.band_N is None else ctrl.saturation

    def nums(a) -> str:
        return " ".join(repr(float(v)) for v in np.asarray(a, float).ravel())

    lines = [
        "# quadpend LQR gains: u = -K e, e the error x - x_ref in the yaw frame (yaw error wrapped and limited),",
        "# with the modelled motor thrusts appended (n > n_plant) and predicted through predict_steps pending commands",
        "format quadpend-gains 1",
        f"scenario {setup.scenario.name}",
        f"controller {cfg.type or 'lqr'}",
        f"ctrl_dt_s {setup.context.ctrl_dt_s!r}",
        f"n {pipe.n}",
        f"m {pipe.m}",
        f"n_plant {pipe.n_plant}",
        f"predict_steps {pipe.L}",
        f"max_yaw_error_rad {float(ctrl.front.max_yaw_error_rad)!r}",
        f"saturation {sat}",
        "states " + " ".join(STATES.names),
        "inputs " + " ".join(INPUTS.names),
        f"u_lower_N {nums(pipe.u_lower)}",
        f"u_upper_N {nums(pipe.u_upper)}",
        f"u_initial_N {nums(pipe.u_initial)}",
        f"K {nums(K)}",
        f"A {nums(pipe.A)}",
        f"B {nums(pipe.B)}",
    ]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------- CLI


def _config(text: str):
    text = text.strip()
    if text.startswith("{"):
        try:
            return json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f"--controller: not a JSON mapping ({e.msg})") from None
    return text


class _ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2), as the quadpend CLI's."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())} (see {self.prog} --help)\n")


def main(argv: list[str] | None = None) -> int:
    ap = _ArgumentParser(prog="python -m quadpend.bridge", description="serve a quadpend controller over the bridge")
    sub = ap.add_subparsers(dest="command", required=True)
    s = sub.add_parser("serve", help="listen, and answer every simulator that connects with a controller")
    s.add_argument(
        "--controller", default="lqr", help="a controller type (lqr, mpc, ...) or a JSON {type: ...} mapping"
    )
    s.add_argument(
        "--scenario", default=None, help="design it for this scenario (default: the one the handshake names)"
    )
    s.add_argument("--address", default=f"{wire.DEFAULT_HOST}:{wire.DEFAULT_PORT}", help="HOST:PORT (port 0: any free)")
    s.add_argument(
        "--allow-remote", action="store_true", help="listen on a host that is not loopback (no authentication)"
    )
    s.add_argument("--connections", type=int, default=None, help="serve this many simulators, then exit")
    args = ap.parse_args(argv)
    try:
        factory = controller_factory(_config(args.controller), args.scenario)
        srv = Server(factory, args.address, args.allow_remote)
    except (ValueError, OSError) as e:
        print(f"python -m quadpend.bridge: error: {e}", file=sys.stderr)
        return 2
    print(f"quadpend.bridge: listening on {srv.address}", flush=True)
    try:
        srv.serve(args.connections)
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
