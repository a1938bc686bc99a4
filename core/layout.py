"""Named layout of the paper's 16-state vector and the 4 rotor inputs.

State order (paper eq. 6)::

    r rdot x xdot beta betadot | s sdot y ydot gamma gammadot | z zdot | alpha alphadot

Conventions (world frame z-up; see README "State conventions"):

* ``x, y, z`` [m], ``xdot, ydot, zdot`` [m/s]: vehicle centre of mass in the world frame.
* ``alpha, beta, gamma`` [rad]: yaw, pitch, roll of the Z-Y-X Euler sequence
  ``R_WB = Rz(alpha) Ry(beta) Rx(gamma)``; their rates in rad/s.
* ``r`` [m]: pendulum centre of mass minus pivot along world +x.
* ``s`` [m]: pendulum centre of mass minus pivot along world **-y**. With this sign, s is L times the
  pendulum's tilt about +x (the roll axis), just as r is L times its tilt about +y (the pitch axis),
  and the paper's linear model (s'' = g/L s - g gamma, y'' = -g gamma) holds with physical y, gamma.
* Inputs ``u1..u4`` [N]: rotor thrust deviations from hover (rotors 1, 2 on the +x/-x arm, 3, 4 on
  the -y/+y arm).

Every array indexed by state or input goes through these names; never write ``x[4]``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from quadpend.core.suggest import did_you_mean

STATE_NAMES: tuple[str, ...] = (
    "r",
    "rdot",
    "x",
    "xdot",
    "beta",
    "betadot",
    "s",
    "sdot",
    "y",
    "ydot",
    "gamma",
    "gammadot",
    "z",
    "zdot",
    "alpha",
    "alphadot",
)
INPUT_NAMES: tuple[str, ...] = ("u1", "u2", "u3", "u4")

STATE_UNITS: dict[str, str] = {
    "r": "m",
    "rdot": "m/s",
    "x": "m",
    "xdot": "m/s",
    "beta": "rad",
    "betadot": "rad/s",
    "s": "m",
    "sdot": "m/s",
    "y": "m",
    "ydot": "m/s",
    "gamma": "rad",
    "gammadot": "rad/s",
    "z": "m",
    "zdot": "m/s",
    "alpha": "rad",
    "alphadot": "rad/s",
}


class UnknownNameError(KeyError):
    """A state or input name that the layout does not know."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0])


@dataclass(frozen=True)
class Layout:
    """Names of the entries of a vector, resolved to indices once."""

    names: tuple[str, ...]
    kind: str = "state"
    #: name -> index, built once from ``names`` (not an argument, not compared, not shown)
    _index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_index", {n: i for i, n in enumerate(self.names)})

    @property
    def size(self) -> int:
        return len(self.names)

    def __len__(self) -> int:
        return len(self.names)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def index(self, name: str) -> int:
        """Index of ``name``; raises :class:`UnknownNameError` listing the known names."""
        try:
            return self._index[name]
        except KeyError:
            raise UnknownNameError(
                f"unknown {self.kind} {name!r}{did_you_mean(name, self.names)}; known: {', '.join(self.names)}"
            ) from None

    def indices(self, names: Iterable[str]) -> list[int]:
        return [self.index(n) for n in names]

    def known(self, names):
        """``names`` (names, or a mapping keyed by them) unchanged if the layout has every one;
        otherwise a ``ValueError`` listing the known names (what a schema validator raises)."""
        for n in names:
            if n not in self:
                raise ValueError(
                    f"unknown {self.kind} {n!r}{did_you_mean(n, self.names)}; known: {', '.join(self.names)}"
                )
        return names

    def vector(self, values: Mapping[str, float] | None = None, fill: float = 0.0) -> np.ndarray:
        """Array of length ``size`` with ``values`` placed by name, ``fill`` elsewhere."""
        v = np.full(self.size, fill, dtype=float)
        for name, val in (values or {}).items():
            v[self.index(name)] = float(val)
        return v

    def as_dict(self, v: np.ndarray) -> dict[str, float]:
        v = np.asarray(v)
        if v.shape != (self.size,):
            raise ValueError(f"expected a {self.kind} vector of shape ({self.size},), got {v.shape}")
        return {n: float(v[i]) for i, n in enumerate(self.names)}


STATES = Layout(STATE_NAMES, "state")
INPUTS = Layout(INPUT_NAMES, "input")
