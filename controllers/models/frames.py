"""The yaw-aligned frame in which every hover controller works.

The hover model (:mod:`quadpend.controllers.models.linear`) is linearised at yaw 0. Gravity is along world z,
so the plant at heading ``psi`` is the plant at heading 0 rotated about z: expressing the planar
quantities in the frame ``Y`` turned by ``psi`` (``v_Y = Rz(-psi) v_W``) makes the yaw-0 design
exact at any heading. Pitch ``beta`` and roll ``gamma`` are already yaw-relative (``R_WB =
Rz(alpha) Ry(beta) Rx(gamma)``) and ``z`` and ``alpha`` are unchanged; the yaw error is wrapped to
(-pi, pi] so that a turn across +-pi takes the short way.

Planar pairs of the 16-state (world frame in the layout, see :mod:`quadpend.core.layout`):

* ``(x, y)`` and ``(xdot, ydot)``: vectors, rotated by ``Rz(-psi)``.
* ``(r, s)`` and ``(rdot, sdot)``: the pendulum offset is the world vector ``(r, -s)`` (``s`` is
  the offset along **-y**), so the pair itself turns by ``Rz(+psi)``.

The wind-force disturbance ``(d_x, d_y)`` is a world vector like ``(x, y)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from quadpend.core.layout import STATES
from quadpend.core.rotations import wrap_angle

#: (first, second, sign): the pair turns by Rz(sign * -psi) into the yaw frame.
VECTOR_PAIRS: tuple[tuple[str, str, int], ...] = (
    ("x", "y", 1),
    ("xdot", "ydot", 1),
    ("r", "s", -1),
    ("rdot", "sdot", -1),
)
ALPHA = STATES.index("alpha")


def pair_indices(names: Sequence[str], pairs=VECTOR_PAIRS) -> list[tuple[int, int, int]]:
    """(i, j, sign) of every planar pair present in ``names``; raises ValueError when only one
    member of a pair is present (such a vector cannot be turned into the yaw frame)."""
    names = list(names)
    out = []
    for a, b, sign in pairs:
        if (a in names) != (b in names):
            have, miss = (a, b) if a in names else (b, a)
            raise ValueError(
                f"{have!r} without {miss!r}: the controllers work in the yaw-aligned frame, "
                f"so planar quantities are measured in pairs ({a}, {b})"
            )
        if a in names:
            out.append((names.index(a), names.index(b), sign))
    return out


STATE_PAIRS = pair_indices(STATES.names)


def rotate_pairs(v: np.ndarray, psi: float, pairs: list[tuple[int, int, int]] = STATE_PAIRS) -> np.ndarray:
    """A copy of ``v`` with each planar pair expressed in the frame turned by ``psi`` (rad) from the
    frame ``v`` is in (``psi`` > 0: world -> yaw frame; ``-psi``: back)."""
    return np.array(_rotated(np.asarray(v, dtype=float).tolist(), psi, pairs))


def rotate_pairs_rows(V: np.ndarray, psi: float, pairs: list[tuple[int, int, int]] = STATE_PAIRS) -> np.ndarray:
    """:func:`rotate_pairs` of every row of ``V`` (k, n) (a trajectory), vectorised."""
    out = np.array(V, dtype=float)
    c, s = math.cos(psi), math.sin(psi)
    for i, j, sign in pairs:
        a, b = out[:, i].copy(), out[:, j].copy()
        out[:, i] = c * a + sign * s * b
        out[:, j] = -sign * s * a + c * b
    return out


def _rotated(vals: list[float], psi: float, pairs: list[tuple[int, int, int]]) -> list[float]:
    """:func:`rotate_pairs` on plain floats (this runs every control step)."""
    c, s = math.cos(psi), math.sin(psi)
    out = list(vals)
    for i, j, sign in pairs:
        a, b = vals[i], vals[j]
        out[i] = c * a + sign * s * b
        out[j] = -sign * s * a + c * b
    return out


def yaw_error(x_hat: np.ndarray, x_ref: np.ndarray, max_yaw_error_rad: float = math.inf) -> np.ndarray:
    """The 16-state error ``x_hat - x_ref`` (world frame) in the yaw frame of the current heading
    ``x_hat[alpha]``, with the yaw error wrapped to (-pi, pi] and limited (:func:`clip_yaw`)."""
    xs = np.asarray(x_hat, dtype=float).tolist()
    d = [a - b for a, b in zip(xs, np.asarray(x_ref, dtype=float).tolist(), strict=True)]  # (as numpy's, bit for bit)
    e = _rotated(d, xs[ALPHA], STATE_PAIRS)
    e[ALPHA] = clip_yaw(wrap_angle(e[ALPHA]), max_yaw_error_rad)
    return np.array(e)


def clip_yaw(e_alpha: float, max_yaw_error_rad: float) -> float:
    """A wrapped yaw error limited to +-``max_yaw_error_rad``: a large turn then proceeds at a bounded
    yaw rate. The hover model (and the yaw frame) assume the heading changes slowly; turning by
    2-3 rad at full authority while translating made aggressive tunings fall."""
    return max(-max_yaw_error_rad, min(max_yaw_error_rad, e_alpha))


def reference_heading_frame(e: np.ndarray) -> np.ndarray:
    """The yaw-frame error ``e`` (of :func:`yaw_error`, 16 or more entries) re-expressed in the frame of
    the reference heading: the planar pairs turned by ``+e[alpha]``. In that frame the vehicle's heading
    is ``e[alpha]`` itself (as limited by :func:`clip_yaw`: the frame follows the vehicle beyond the
    limit), which a model with the heading in its dynamics (the nonlinear model) needs; the hover model
    ignores the difference (first order in the yaw error)."""
    return rotate_pairs(e, -float(e[ALPHA]))
