"""The bridge's wire protocol (version 1): frames between the simulator and a controller in another
process, in any language. The spec is docs/explanation/bridge-protocol.md; this module is its
Python reading, used by both ends (:mod:`quadpend.controllers.external`, the simulator side, and
:mod:`quadpend.bridge`, the reference client).

Every frame is an 8-byte header, little-endian ``u32 payload_bytes, u16 type, u16 version``, then
``payload_bytes`` bytes. Numbers are little-endian: counts ``u32``, values IEEE-754 ``f64``; a text
is ``u32 length`` then that many bytes of UTF-8. Nothing here allocates more than a bound known
before the bytes are read: a header announcing more than its frame type may hold is refused
before its payload is read.
"""

from __future__ import annotations

import math
import socket
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

#: the protocol version this module speaks (the header of every frame carries it)
VERSION = 1
#: where a controller listens by default (the simulator connects there)
DEFAULT_PORT = 4570
DEFAULT_HOST = "127.0.0.1"

HEADER = struct.Struct("<IHH")
HEADER_BYTES = HEADER.size

# frame types
HELLO = 1  # simulator -> controller, once per connection: what the controller is to control
WELCOME = 2  # controller -> simulator, the answer to HELLO: what it will send back
RESET = 3  # simulator -> controller: an episode starts (the controller forgets its state)
MEASUREMENT = 4  # simulator -> controller, per control instant
COMMAND = 5  # controller -> simulator, the answer to each MEASUREMENT
END = 6  # simulator -> controller: no more episodes on this connection
ERROR = 7  # either way: a one-line reason, then the sender closes
FRAME_NAMES = {
    HELLO: "HELLO",
    WELCOME: "WELCOME",
    RESET: "RESET",
    MEASUREMENT: "MEASUREMENT",
    COMMAND: "COMMAND",
    END: "END",
    ERROR: "ERROR",
}

#: bounds both ends enforce (a frame beyond them is refused before its payload is read)
MAX_TEXT_BYTES = 256  # a name, or an ERROR's message
MAX_DIAGNOSTICS = 64  # named scalar diagnostics a controller may send per COMMAND
MAX_CHANNELS = 256
MAX_MODEL_STATES = 64
#: a HELLO's bound: counts, scalars, bands, A and B, and every name at its longest
MAX_HELLO_BYTES = (
    4 * 8
    + 8 * 3
    + 8 * 3 * 16
    + 8 * (MAX_MODEL_STATES * MAX_MODEL_STATES + MAX_MODEL_STATES * 16)
    + (4 + MAX_TEXT_BYTES) * (1 + 3 * MAX_CHANNELS)
)
#: a WELCOME's bound: flags, count, the controller's name and its diagnostics' names
MAX_WELCOME_BYTES = 8 + (4 + MAX_TEXT_BYTES) * (1 + MAX_DIAGNOSTICS)
MAX_ERROR_BYTES = 4 + MAX_TEXT_BYTES

_U32 = struct.Struct("<I")
_HELLO_COUNTS = struct.Struct("<8I")  # n_y, n_x, n_u, n_e, latency_steps, n_ctrl, n_model, max_diagnostics
_HELLO_SCALARS = struct.Struct("<3d")  # ctrl_dt_s, physics_dt_s, hover_thrust_N
_WELCOME_HEAD = struct.Struct("<II")  # flags (bit 0: COMMAND carries x_hat), n_diagnostics
_STEP_HEAD = struct.Struct("<II")  # episode, k (control step)
WELCOME_X_HAT = 1


class ProtocolError(RuntimeError):
    """The other end broke the protocol, went away or did not answer in time (one line)."""


@dataclass(frozen=True)
class Hello:
    """What the simulator tells a controller once per connection (the HELLO frame).

    Attributes:
        scenario: the scenario's name.
        ctrl_dt_s: control period, s; physics_dt_s: physics step, s; hover_thrust_N: the feed-forward
            per rotor the commands are deviations from, N.
        channels: measured channel names (``y`` order); states: the 16 state names (``x_ref``
            order); inputs: the rotor names (``u_N`` order); extras: names of the reference extras
            (NaN in a MEASUREMENT where one is absent at that instant).
        u_lower_N, u_upper_N: (n_u,) the thrust band (deviations, N); u_initial_N: (n_u,) the
            deviation held before t = 0.
        latency_steps: control periods between a command and its reaching the motors.
        n_ctrl: control instants in an episode (at most).
        A, B: the discrete design model at the control period ((n, n), (n, n_u)), or empty (0, 0).
        max_diagnostics: how many named diagnostics a WELCOME may declare.
    """

    scenario: str
    ctrl_dt_s: float
    physics_dt_s: float
    hover_thrust_N: float
    channels: tuple[str, ...]
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    extras: tuple[str, ...]
    u_lower_N: np.ndarray
    u_upper_N: np.ndarray
    u_initial_N: np.ndarray
    latency_steps: int
    n_ctrl: int
    A: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    B: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    max_diagnostics: int = MAX_DIAGNOSTICS

    def measurement_bytes(self) -> int:
        """Payload bytes of a MEASUREMENT: episode, k, t, y, valid, x_ref, extras."""
        return _STEP_HEAD.size + 8 * (1 + 2 * len(self.channels) + len(self.states) + len(self.extras))

    def command_bytes(self, welcome: Welcome) -> int:
        """Payload bytes of a COMMAND: episode, k, u, x_hat (if declared), diagnostics."""
        return _STEP_HEAD.size + 8 * (
            len(self.inputs) + (len(self.states) if welcome.x_hat else 0) + len(welcome.diagnostics)
        )


@dataclass(frozen=True)
class Welcome:
    """A controller's answer to HELLO: its name, whether its COMMANDs carry ``x_hat``, and the names
    of the scalar diagnostics each COMMAND carries (in that order)."""

    controller: str = ""
    x_hat: bool = False
    diagnostics: tuple[str, ...] = ()


# ---------------------------------------------------------------------------------------------- text


def _text(s: str) -> bytes:
    b = s.encode("utf-8")
    if len(b) > MAX_TEXT_BYTES:
        b = b[:MAX_TEXT_BYTES].decode("utf-8", "ignore").encode("utf-8")
    return _U32.pack(len(b)) + b


class _Reader:
    """Reads a payload front to back; any overrun is a ProtocolError naming the frame."""

    def __init__(self, buf: bytes | memoryview, what: str):
        self.buf, self.pos, self.what = memoryview(buf), 0, what

    def take(self, n: int) -> memoryview:
        if n < 0 or self.pos + n > len(self.buf):
            raise ProtocolError(f"{self.what} frame is short ({len(self.buf)} bytes)")
        out = self.buf[self.pos : self.pos + n]
        self.pos += n
        return out

    def unpack(self, st: struct.Struct) -> tuple:
        return st.unpack(self.take(st.size))

    def f64(self, n: int) -> np.ndarray:
        return np.frombuffer(self.take(8 * n), dtype="<f8").astype(float)

    def text(self) -> str:
        (n,) = self.unpack(_U32)
        if n > MAX_TEXT_BYTES:
            raise ProtocolError(f"{self.what} frame has a text of {n} bytes (at most {MAX_TEXT_BYTES})")
        try:
            return bytes(self.take(n)).decode("utf-8")
        except UnicodeDecodeError:
            raise ProtocolError(f"{self.what} frame has a text that is not UTF-8") from None

    def done(self) -> None:
        if self.pos != len(self.buf):
            raise ProtocolError(f"{self.what} frame has {len(self.buf) - self.pos} bytes too many")


# --------------------------------------------------------------------------------------- the frames


def frame(ftype: int, payload: bytes = b"") -> bytes:
    return HEADER.pack(len(payload), ftype, VERSION) + payload


def encode_hello(h: Hello) -> bytes:
    n_model = h.A.shape[0] if h.A.size else 0
    counts = _HELLO_COUNTS.pack(
        len(h.channels),
        len(h.states),
        len(h.inputs),
        len(h.extras),
        h.latency_steps,
        h.n_ctrl,
        n_model,
        h.max_diagnostics,
    )
    parts = [
        counts,
        _HELLO_SCALARS.pack(h.ctrl_dt_s, h.physics_dt_s, h.hover_thrust_N),
        *(np.ascontiguousarray(a, "<f8").tobytes() for a in (h.u_lower_N, h.u_upper_N, h.u_initial_N)),
    ]
    if n_model:
        parts += [np.ascontiguousarray(h.A, "<f8").tobytes(), np.ascontiguousarray(h.B, "<f8").tobytes()]
    parts += [_text(h.scenario), *(_text(n) for names in (h.channels, h.states, h.inputs, h.extras) for n in names)]
    return frame(HELLO, b"".join(parts))


def decode_hello(payload) -> Hello:
    r = _Reader(payload, "HELLO")
    n_y, n_x, n_u, n_e, latency, n_ctrl, n_model, max_diag = r.unpack(_HELLO_COUNTS)
    if max(n_y, n_x, n_e) > MAX_CHANNELS or n_u > 16 or n_model > MAX_MODEL_STATES:
        raise ProtocolError(f"HELLO frame announces too many names ({n_y} channels, {n_x} states, {n_u} inputs)")
    ctrl_dt, phys_dt, hover = r.unpack(_HELLO_SCALARS)
    lo, hi, u0 = r.f64(n_u), r.f64(n_u), r.f64(n_u)
    A = r.f64(n_model * n_model).reshape(n_model, n_model) if n_model else np.zeros((0, 0))
    B = r.f64(n_model * n_u).reshape(n_model, n_u) if n_model else np.zeros((0, 0))
    scenario = r.text()
    channels, states, inputs, extras = (tuple(r.text() for _ in range(n)) for n in (n_y, n_x, n_u, n_e))
    r.done()
    return Hello(
        scenario, ctrl_dt, phys_dt, hover, channels, states, inputs, extras, lo, hi, u0, latency, n_ctrl, A, B, max_diag
    )


def encode_welcome(w: Welcome) -> bytes:
    head = _WELCOME_HEAD.pack(WELCOME_X_HAT if w.x_hat else 0, len(w.diagnostics))
    return frame(WELCOME, head + _text(w.controller) + b"".join(_text(d) for d in w.diagnostics))


def decode_welcome(payload, max_diagnostics: int = MAX_DIAGNOSTICS) -> Welcome:
    r = _Reader(payload, "WELCOME")
    flags, n_diag = r.unpack(_WELCOME_HEAD)
    if n_diag > max_diagnostics:
        raise ProtocolError(f"WELCOME frame declares {n_diag} diagnostics (at most {max_diagnostics})")
    name = r.text()
    diags = tuple(r.text() for _ in range(n_diag))
    r.done()
    bad = [d for d in diags if not d.isidentifier()]
    if bad:
        raise ProtocolError(f"WELCOME frame: diagnostic name {bad[0]!r} is not an identifier")
    if len(set(diags)) != len(diags):
        raise ProtocolError("WELCOME frame names a diagnostic twice")
    return Welcome(name, bool(flags & WELCOME_X_HAT), diags)


def encode_reset(episode: int) -> bytes:
    return frame(RESET, _U32.pack(episode))


def encode_measurement(
    episode: int, k: int, t_s: float, y: np.ndarray, valid: np.ndarray, x_ref: np.ndarray, extras: Sequence[float]
) -> bytes:
    vals = np.concatenate([[t_s], y, valid.astype(float), x_ref, extras])
    return frame(MEASUREMENT, _STEP_HEAD.pack(episode, k) + vals.astype("<f8", copy=False).tobytes())


def decode_measurement(payload, hello: Hello) -> tuple[int, int, float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(episode, k, t_s, y, valid (bool), x_ref, extras) of a MEASUREMENT (read-only arrays)."""
    if len(payload) != hello.measurement_bytes():
        raise ProtocolError(f"MEASUREMENT frame has {len(payload)} bytes, expected {hello.measurement_bytes()}")
    episode, k = _STEP_HEAD.unpack_from(payload, 0)
    v = np.frombuffer(payload, dtype="<f8", offset=_STEP_HEAD.size)
    ny, nx = len(hello.channels), len(hello.states)
    y = v[1 : 1 + ny]
    valid = v[1 + ny : 1 + 2 * ny] != 0.0
    valid.flags.writeable = False
    x_ref = v[1 + 2 * ny : 1 + 2 * ny + nx]
    return episode, k, float(v[0]), y, valid, x_ref, v[1 + 2 * ny + nx :]


def encode_command(episode: int, k: int, u_N, x_hat=None, diagnostics=()) -> bytes:
    parts = [np.asarray(u_N, float).ravel()]
    if x_hat is not None:
        parts.append(np.asarray(x_hat, float).ravel())
    if len(diagnostics):
        parts.append(np.asarray(diagnostics, float).ravel())
    return frame(COMMAND, _STEP_HEAD.pack(episode, k) + np.concatenate(parts).astype("<f8", copy=False).tobytes())


def decode_command(payload, hello: Hello, welcome: Welcome) -> tuple[int, int, np.ndarray, np.ndarray | None, dict]:
    """(episode, k, u_N, x_hat or None, {diagnostic: value}) of a COMMAND."""
    want = hello.command_bytes(welcome)
    if len(payload) != want:
        raise ProtocolError(f"COMMAND frame has {len(payload)} bytes, expected {want}")
    episode, k = _STEP_HEAD.unpack_from(payload, 0)
    v = np.frombuffer(payload, dtype="<f8", offset=_STEP_HEAD.size)
    nu, nx = len(hello.inputs), len(hello.states)
    u = v[:nu].copy()
    x_hat = v[nu : nu + nx].copy() if welcome.x_hat else None
    d = v[nu + (nx if welcome.x_hat else 0) :].tolist()
    return episode, k, u, x_hat, dict(zip(welcome.diagnostics, d))


def encode_error(message: str) -> bytes:
    return frame(ERROR, _text(" ".join(str(message).split())))


def decode_error(payload) -> str:
    r = _Reader(payload, "ERROR")
    text = r.text()
    r.done()
    return text


# ----------------------------------------------------------------------------------------- sockets


def parse_address(address: str, allow_remote: bool = False) -> tuple[str, int]:
    """(host, port) of ``HOST:PORT`` (or ``:PORT``, ``PORT``: loopback). A host that is not a loopback
    address is refused unless ``allow_remote`` (the protocol has neither authentication nor
    encryption: see docs/explanation/bridge-protocol.md). ValueError says why."""
    text = str(address).strip()
    host, sep, port_s = text.rpartition(":")
    if not sep:
        host, port_s = "", text
    host = host.strip("[]") or DEFAULT_HOST
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"address {address!r}: expected HOST:PORT, e.g. 127.0.0.1:{DEFAULT_PORT}") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"address {address!r}: port {port} is not in 0..65535")
    if not allow_remote and not is_loopback(host):
        raise ValueError(
            f"address {address!r}: {host} is not a loopback address; the bridge has no authentication "
            "or encryption, so another host needs allow_remote: true (--allow-remote)"
        )
    return host, port


def is_loopback(host: str) -> bool:
    import ipaddress

    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class Channel:
    """A connected socket speaking frames, every read bounded in time (``timeout_s`` per frame) and
    in size (the caller says how many payload bytes a frame of each type may have).

    The socket is blocking with the kernel's receive and send timeouts (``SO_RCVTIMEO``,
    ``SO_SNDTIMEO``), so a round trip costs one ``send`` and usually one ``recv`` (no ``poll`` before
    each call); what one ``recv`` brings beyond a frame is kept for the next (bounded: a read is asked
    for only while a frame within its bound is incomplete)."""

    def __init__(self, sock: socket.socket, timeout_s: float, peer: str):
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock, self.peer = sock, peer
        self._buf = bytearray()
        self._kernel_timeouts = hasattr(socket, "SO_RCVTIMEO")
        if self._kernel_timeouts:
            sock.settimeout(None)
        self.timeout_s = timeout_s

    @property
    def timeout_s(self) -> float:
        """The longest wait for a frame (and for a send to make progress), s."""
        return self._timeout_s

    @timeout_s.setter
    def timeout_s(self, value: float) -> None:
        self._timeout_s = float(value)
        self._set_timeout(self._timeout_s)

    def _set_timeout(self, seconds: float) -> None:
        if not self._kernel_timeouts:
            self.sock.settimeout(max(seconds, 1e-6))
            return
        sec = int(seconds)
        usec = max(int((seconds - sec) * 1e6), 1 if sec == 0 else 0)
        tv = struct.pack("ll", sec, usec)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, tv)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDTIMEO, tv)
        except OSError:  # (a platform without them: Python's own timeouts)
            self._kernel_timeouts = False
            self.sock.settimeout(max(seconds, 1e-6))

    def send(self, data: bytes) -> None:
        try:
            self.sock.sendall(data)
        except (TimeoutError, BlockingIOError):
            raise ProtocolError(f"{self.peer} took no data for {self._timeout_s:g} s") from None
        except OSError as e:
            raise ProtocolError(f"{self.peer} went away ({e.strerror or e})") from None

    def _fill(self, deadline: float, what: str, first: bool) -> None:
        """One ``recv`` onto the buffer: the first of a frame waits ``timeout_s``, a later one what is
        left until the frame's deadline."""
        late = f"{self.peer} did not answer within {self._timeout_s:g} s (waiting for {what})"
        if not first:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ProtocolError(late)
            self._set_timeout(left)
        try:
            chunk = self.sock.recv(65536)
        except (TimeoutError, BlockingIOError):
            raise ProtocolError(late) from None
        except OSError as e:
            raise ProtocolError(f"{self.peer} went away ({e.strerror or e}) while we waited for {what}") from None
        finally:
            if not first:
                self._set_timeout(self._timeout_s)
        if not chunk:
            raise ProtocolError(
                f"{self.peer} closed the connection " + ("mid-frame" if self._buf else f"while we waited for {what}")
            )
        self._buf += chunk

    def recv(self, limits: dict[int, int], what: str) -> tuple[int, bytes]:
        """(type, payload) of the next frame; ``limits`` maps each frame type expected here to its
        largest payload (an ERROR frame is always accepted, and raised as the peer's message)."""
        deadline = time.monotonic() + self._timeout_s
        buf, first = self._buf, True
        while len(buf) < HEADER_BYTES:
            self._fill(deadline, what, first)
            first = False
        n, ftype, version = HEADER.unpack_from(buf, 0)
        if version != VERSION:
            raise ProtocolError(f"{self.peer} speaks protocol version {version}; this end speaks {VERSION}")
        if ftype == ERROR:
            if n > MAX_ERROR_BYTES:
                raise ProtocolError(f"{self.peer} sent an ERROR frame of {n} bytes (at most {MAX_ERROR_BYTES})")
        elif ftype not in limits:
            name = FRAME_NAMES.get(ftype, f"unknown frame type {ftype}")
            raise ProtocolError(f"{self.peer} sent {name} where {what} was expected")
        elif n > limits[ftype]:
            raise ProtocolError(f"{self.peer} sent a {FRAME_NAMES[ftype]} frame of {n} bytes (at most {limits[ftype]})")
        end = HEADER_BYTES + n
        while len(buf) < end:
            self._fill(deadline, what, first)
            first = False
        payload = bytes(buf[HEADER_BYTES:end])
        del buf[:end]
        if ftype == ERROR:
            raise ProtocolError(f"{self.peer} reported an error: {decode_error(payload)}")
        return ftype, payload

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


def finite(values) -> bool:
    return all(map(math.isfinite, values))
