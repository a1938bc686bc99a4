"""Sensor models: what a controller may read. Motion capture (positions, attitude), pendulum
tracking (r, s), gyro (body rates), or a full-state sensor; each channel with white noise, bias and
dropout, all drawn from one injected ``numpy.random.Generator``."""

from __future__ import annotations

import numpy as np

from quadpend.core.interface import Measurement, frozen
from quadpend.core.layout import STATES
from quadpend.core.rotations import euler_rate_matrix

_GYRO = {"omega_x": 0, "omega_y": 1, "omega_z": 2}
_RATES = STATES.indices(["gammadot", "betadot", "alphadot"])
_B, _G = STATES.index("beta"), STATES.index("gamma")


class SensorSuite:
    """Measures named channels of the true 16-state.

    Args:
        channels: channel names: 16-state names (m, m/s, rad, rad/s) or ``omega_x/y/z`` (body rates, rad/s).
        noise_std: (len(channels),) white-noise standard deviation per channel, SI units.
        bias: (len(channels),) constant offset per channel.
        dropout_prob: probability that a channel's sample is lost (the last valid value is held).
        rng: the generator all noise is drawn from.
    """

    def __init__(
        self,
        channels: tuple[str, ...],
        noise_std: np.ndarray,
        bias: np.ndarray,
        dropout_prob: float,
        rng: np.random.Generator,
    ):
        self.names = tuple(channels)
        self.noise_std = np.asarray(noise_std, float)
        self.bias = np.asarray(bias, float)
        self.dropout_prob = float(dropout_prob)
        self.rng = rng
        self._state_ch = [(i, STATES.index(n)) for i, n in enumerate(self.names) if n in STATES]
        self._gyro_ch = [(i, _GYRO[n]) for i, n in enumerate(self.names) if n in _GYRO]
        self._si = np.array([c for c, _ in self._state_ch], dtype=int)
        self._sx = np.array([s for _, s in self._state_ch], dtype=int)
        self._noisy = bool(np.any(self.noise_std > 0))
        # every state in layout order, no gyro: a channel's value is the state's (no gather per step)
        self._whole_state = self.names == STATES.names
        self._all_valid = frozen(np.ones(len(self.names), bool))  # shared by every instant without dropout
        self._last: np.ndarray | None = None

    def __setstate__(self, state):  # pickle and deepcopy give writeable copies: immutable again
        self.__dict__.update(state)
        self._all_valid = frozen(self._all_valid)

    def reset(self) -> None:
        self._last = None

    def clean(self, x: np.ndarray) -> np.ndarray:
        """Noise-free channel values of the true state ``x`` (16,)."""
        y = np.empty(len(self.names))
        y[self._si] = x[self._sx]
        if self._gyro_ch:
            omega_B = euler_rate_matrix(x[_B], x[_G]) @ x[_RATES]
            for i, k in self._gyro_ch:
                y[i] = omega_B[k]
        return y

    def measure(self, t_s: float, x: np.ndarray) -> Measurement:
        """The channels at time ``t_s`` (s) of the true state ``x`` (16,): clean value + bias + noise,
        a dropped sample holding the last valid value. Without dropout ``valid`` is one all-True array
        shared by every instant, on immutable memory (:func:`~quadpend.core.interface.frozen`)."""
        y = (x if self._whole_state else self.clean(x)) + self.bias
        if self._noisy:
            y += self.noise_std * self.rng.standard_normal(y.size)
        valid = self._all_valid
        if self.dropout_prob > 0:
            valid = self.rng.random(y.size) >= self.dropout_prob
            if self._last is not None:
                y = np.where(valid, y, self._last)
            self._last = y.copy()  # what a dropped sample holds: its own copy (the receiver may write into y)
        return Measurement(t_s, self.names, y, valid)
