"""A misbehaving controller for the bridge's fault tests, run as a real process:
``python tests/bridge_peer.py MODE [STEP]``. It listens on a free loopback port (printing
``listening on HOST:PORT``), answers the handshake, and answers each MEASUREMENT with a zero
command until control step STEP (default 5), where MODE decides what it does instead:

silent (never answers), hangup (closes the connection), short (a COMMAND 8 bytes short), oversized
(a header announcing 2 GiB), wrong_version (a COMMAND of protocol version 2), nan (NaN thrusts),
wrong_step (answers another step), error (an ERROR frame), garbage (random bytes), reserved (a diagnostic named compute_ms). Modes ending in
``_welcome`` misbehave in place of the WELCOME instead; ``no_welcome`` accepts and never answers.
``slow_lqr MS``: lqr_hover's LQR served by quadpend.bridge, sleeping MS milliseconds per step.
"""

from __future__ import annotations

import math
import os
import socket
import sys
import time

from quadpend.core import wire

mode = sys.argv[1]
at = int(sys.argv[2]) if len(sys.argv) > 2 else 5
srv = socket.create_server(("127.0.0.1", 0))
print(f"listening on 127.0.0.1:{srv.getsockname()[1]}", flush=True)
sock, _ = srv.accept()
if mode == "slow_lqr":
    import quadpend
    from quadpend.bridge import serve_connection

    class Slow:
        def __init__(self):
            self.inner = quadpend.make_controller("lqr", "lqr_hover")

        def reset(self):
            self.inner.reset()

        def step(self, meas, ref):
            time.sleep(at / 1000)
            return self.inner.step(meas, ref)

    serve_connection(wire.Channel(sock, 60.0, "simulator"), lambda hello: Slow())
    sys.exit(0)
ch = wire.Channel(sock, 60.0, "simulator")
_, payload = ch.recv({wire.HELLO: wire.MAX_HELLO_BYTES}, "HELLO")
hello = wire.decode_hello(payload)


def misbehave(what: str, good: bytes) -> None:
    """Do ``what`` instead of sending the frame ``good``; then hold the connection open a while."""
    if what == "silent" or what == "no":
        time.sleep(60)
    elif what == "hangup":
        sock.close()
        sys.exit(0)
    elif what == "short":
        n = len(good) - wire.HEADER_BYTES - 8
        _, t, v = wire.HEADER.unpack(good[: wire.HEADER_BYTES])
        sock.sendall(wire.HEADER.pack(n, t, v) + good[wire.HEADER_BYTES : wire.HEADER_BYTES + n])
    elif what == "oversized":
        _, t, v = wire.HEADER.unpack(good[: wire.HEADER_BYTES])
        sock.sendall(wire.HEADER.pack(2**31, t, v) + b"\0" * 64)
    elif what == "wrong_version":
        n, t, _ = wire.HEADER.unpack(good[: wire.HEADER_BYTES])
        sock.sendall(wire.HEADER.pack(n, t, 2) + good[wire.HEADER_BYTES :])
    elif what == "error":
        ch.send(wire.encode_error("the peer gave up"))
    elif what == "reserved":  # a diagnostic named as the runner's own
        ch.send(wire.encode_welcome(wire.Welcome("peer", False, ("compute_ms",))))
    elif what == "garbage":
        sock.sendall(os.urandom(4096))
    time.sleep(30)
    sys.exit(0)


welcome = wire.encode_welcome(wire.Welcome("peer", False, ()))
if mode.endswith("_welcome"):
    misbehave(mode.removesuffix("_welcome"), welcome)
ch.send(welcome)
limits = {wire.RESET: 4, wire.MEASUREMENT: hello.measurement_bytes(), wire.END: 0}
while True:
    ftype, payload = ch.recv(limits, "a frame")
    if ftype == wire.END:
        break
    if ftype == wire.RESET:
        continue
    episode, k, *_ = wire.decode_measurement(payload, hello)
    u = [0.0] * len(hello.inputs)
    if k == at:
        if mode == "nan":
            u = [math.nan] * len(hello.inputs)
        elif mode == "wrong_step":
            k += 1
        else:
            misbehave(mode, wire.encode_command(episode, k, u))
    ch.send(wire.encode_command(episode, k, u))
