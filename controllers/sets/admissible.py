"""Terminal set X_f (the paper's Algorithm 1) and region of attraction X_N (Algorithm 2), by LPs.

X_f is the maximal constraint-admissible invariant set of the LQR closed loop ``x+ = A_K x``,
``A_K = A - B K`` (Gilbert & Tan 1991, Algorithm 3.2, with the output map extended to [K; E] so that
the input constraints ``|K x| <= u_max`` and the state constraints ``|E x| <= x_max`` are both
admissible). All LPs go to scipy's HiGHS.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import linprog

LP_TOL = 1e-9


class SetError(ValueError):
    """An input that makes the set computation meaningless (e.g. an unbounded X_f)."""


@dataclass
class TerminalSet:
    """``X_f = {x : H x <= h}`` with how it was obtained.

    Attributes:
        H (p, n), h (p,): the irredundant inequalities.
        k_star: the number of extra prediction steps Algorithm 1 needed (t = 0..k*).
        n_before, n_after: inequalities before and after redundancy removal.
        seconds: computation time.
    """

    H: np.ndarray
    h: np.ndarray
    k_star: int
    n_before: int
    n_after: int
    seconds: float = 0.0
    info: dict = field(default_factory=dict)

    def contains(self, x: np.ndarray, tol: float = 1e-9) -> bool:
        return bool(np.all(self.H @ x <= self.h + tol))

    def summary(self) -> dict:
        return {
            "k_star": self.k_star,
            "n_inequalities_before": self.n_before,
            "n_inequalities_after": self.n_after,
            "seconds": self.seconds,
            **self.info,
        }


def _lp_max(c: np.ndarray, A: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray | None]:
    """max c'x s.t. A x <= b (x free): (value, argmax); +inf if unbounded."""
    res = linprog(-c, A_ub=A, b_ub=b, bounds=(None, None), method="highs")
    if res.status == 3:
        return np.inf, None
    if res.status != 0:
        raise SetError(f"LP failed: {res.message}")
    return -res.fun, res.x


def _observable(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Orthonormal basis of the unobservable subspace of (A, C) (empty if observable)."""
    from quadpend.controllers.models.linear import observability_matrix

    _u, s, vt = np.linalg.svd(observability_matrix(A, C))
    rank = int(np.sum(s > s.max() * 1e-10))
    return vt[rank:].T


def maximal_admissible_set(
    A_K: np.ndarray,
    C: np.ndarray,
    b: np.ndarray,
    names: list[str] | None = None,
    max_k: int = 400,
    remove_redundant: bool = True,
) -> TerminalSet:
    """Algorithm 1: ``O_inf = {x : |C A_K^t x| <= b for all t >= 0}`` for a stable ``A_K``.

    Args:
        A_K: (n, n) closed-loop matrix (Schur stable).
        C: (s, n) constrained outputs (rows of K for inputs, rows of I for states), b: (s,) bounds > 0.
        names: the state names, to say which directions are unconstrained when the set is unbounded.
    """
    t0 = time.perf_counter()
    if np.max(np.abs(np.linalg.eigvals(A_K))) >= 1:
        raise SetError("the closed loop A - B K is not stable: no admissible invariant set")
    if np.any(b <= 0):
        raise SetError("constraint bounds must be positive (the origin must be inside)")
    null = _observable(A_K, C)
    if null.size:
        v = null[:, 0]
        which = [names[i] if names else str(i) for i in np.argsort(-np.abs(v)) if abs(v[i]) > 0.1 * np.abs(v).max()][:4]
        raise SetError(
            f"X_f is unbounded: the constraints never see the direction of {', '.join(which)}; "
            "constrain one of these states (or an input that depends on them)"
        )
    # symmetric box constraints |C x| <= b: rows [C; -C]
    rows = [np.vstack([C, -C])]
    rhs = [np.concatenate([b, b])]
    CAk = C.copy()
    k_star = None
    for k in range(max_k):
        H = np.vstack(rows)
        h = np.concatenate(rhs)
        CAk = CAk @ A_K  # C A_K^(k+1)
        done = True
        for i in range(C.shape[0]):  # the set is symmetric: max of -f equals max of f
            val, _ = _lp_max(CAk[i], H, h)
            if val > b[i] + LP_TOL:
                done = False
                break
        if done:
            k_star = k
            break
        rows.append(np.vstack([CAk, -CAk]))
        rhs.append(np.concatenate([b, b]))
    if k_star is None:
        raise SetError(f"Algorithm 1 did not terminate within {max_k} steps")
    H = np.vstack(rows)
    h = np.concatenate(rhs)
    n_before = H.shape[0]
    if remove_redundant:
        H, h = remove_redundancy(H, h)
    return TerminalSet(H, h, k_star, n_before, H.shape[0], time.perf_counter() - t0)


def remove_redundancy(H: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop inequalities implied by the others (one LP each, against the rows kept so far)."""
    # normalise and drop exact duplicates first
    nrm = np.linalg.norm(H, axis=1)
    Hn, hn = H / nrm[:, None], h / nrm
    _, first = np.unique(np.round(np.c_[Hn, hn], 12), axis=0, return_index=True)
    keep = np.zeros(len(h), bool)
    keep[np.sort(first)] = True
    idx = np.nonzero(keep)[0]
    for i in idx:
        keep[i] = False
        A = np.vstack([Hn[keep], Hn[i]])
        b = np.concatenate([hn[keep], [hn[i] + 1.0]])
        val, _ = _lp_max(Hn[i], A, b)
        if val > hn[i] + 1e-9:
            keep[i] = True
    return Hn[keep], hn[keep]


# ---- caching ---------------------------------------------------------------------------------
#: version of the cache entries' layout (a newer layout ignores older entries, which are recomputed)
CACHE_FORMAT = 2
#: the largest cache entry read back, bytes (a set of 10,000 inequalities over 16 states is ~4 MB)
MAX_CACHE_ENTRY_BYTES = 32 * 2**20
#: the most inequalities a cached set may hold (the paper's design has 148)
MAX_CACHED_ROWS = 100_000


def cache_dir() -> Path:
    """Where computed sets are kept: ``sets/`` in :func:`quadpend.core.paths.cache_root`."""
    from quadpend.core.paths import cache_root

    return cache_root() / "sets"


def terminal_set_for(
    A_K: np.ndarray,
    K: np.ndarray,
    u_max: np.ndarray,
    state_idx,
    state_bounds,
    names: list[str] | None = None,
    use_cache: bool = True,
) -> TerminalSet:
    """X_f of the LQR loop for |u| <= u_max (u = -K x) and |x_i| <= bound on the given states, cached."""
    E = np.eye(A_K.shape[0])[list(state_idx)]
    C = np.vstack([K, E])
    b = np.concatenate([np.asarray(u_max, float), np.asarray(state_bounds, float)])
    compute = lambda: maximal_admissible_set(A_K, C, b, names)  # noqa: E731
    if not use_cache:
        return compute()
    verify = lambda xf: is_maximal_admissible_set(xf, A_K, C, b)  # noqa: E731
    return cached_terminal_set(cache_dir(), cache_key(A_K, C, b), compute, n_states=A_K.shape[0], verify=verify)


def is_maximal_admissible_set(xf: TerminalSet, A_K: np.ndarray, C: np.ndarray, b: np.ndarray, tol: float = 1e-7) -> str:
    """Why ``xf`` (a set read back from the cache) is not O_inf of ``(A_K, C, b)``, or "" when it
    passes, checked from the design (cheaply: a set computed for another design -- a renamed cache
    entry -- or with fewer prediction steps fails):

    1. every inequality of ``xf`` is one of Algorithm 1's rows ``+-C_j A_K^t x <= b_j`` (t <= k*),
       normalised (no LP);
    2. the constraints themselves (t = 0) hold on ``xf`` (one LP per constraint; by symmetry the + side);
    3. Algorithm 1's termination test holds at t = k* + 1 (one LP per constraint).

    Not checked: that no row of t = 1..k* was dropped (an entry crafted from this design's own rows);
    that needs the LPs of a recomputation."""
    H, h, k = np.asarray(xf.H, float), np.asarray(xf.h, float), int(xf.k_star)
    if H.shape[1] != A_K.shape[0] or not 0 <= k <= 400:
        return "the set does not fit the design"
    if len(np.unique(np.round(np.c_[H, h], 9), axis=0)) != len(h):
        return "a repeated inequality (the redundancy removal keeps each once)"
    blocks, CAk = [], C.copy()
    for _ in range(k + 2):
        blocks.append(CAk)
        CAk = CAk @ A_K
    genuine = np.vstack(blocks[: k + 1])
    bg = np.tile(b, k + 1)
    nrm = np.linalg.norm(genuine, axis=1)
    G = np.vstack([genuine / nrm[:, None], -genuine / nrm[:, None]])
    g = np.concatenate([bg / nrm, bg / nrm])
    for Hi, hi in zip(H, h):
        d = np.abs(G - Hi).max(axis=1) + np.abs(g - hi)
        if d.min() > tol * max(1.0, abs(hi)):
            return "an inequality that is not one of the design's"
    try:
        for row, bound in zip([*blocks[0], *blocks[k + 1]], [*b, *b]):
            if _lp_max(row, H, h)[0] > bound * (1 + tol) + LP_TOL:
                return "a constraint of the design does not hold on it"
    except SetError as e:
        return str(e)
    return ""


def cache_key(*arrays: np.ndarray, extra: dict | None = None) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(np.round(np.asarray(a, float), 12))
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    h.update(json.dumps(extra or {}, sort_keys=True).encode())
    return h.hexdigest()[:16]


def _digest(H: np.ndarray, h: np.ndarray) -> str:
    """sha256 of a set's inequalities (float64, C order, shape included)."""
    d = hashlib.sha256()
    for a in (H, h):
        a = np.ascontiguousarray(a, dtype=np.float64)
        d.update(str(a.shape).encode())
        d.update(a.tobytes())
    return d.hexdigest()


def read_cache_entry(path: Path, key: str, n_states: int | None = None) -> TerminalSet | None:
    """The set in a cache entry, or None when the entry is missing or not one this version wrote
    intact. Every byte is treated as hostile: the file's size is checked before it is read (a link
    is not followed), then the layout, the key, the shapes and types, finiteness (h > 0: the origin
    inside) and the content digest."""
    from quadpend.core import fsio

    try:
        raw = fsio.read_bytes_capped(path, MAX_CACHE_ENTRY_BYTES, "X_f cache entry")
        doc = json.loads(raw.decode("utf-8"))
    except (OSError, ValueError, RecursionError):  # missing, a link, too big, not UTF-8 / JSON, nested too deep
        return None
    try:
        if not (isinstance(doc, dict) and doc.get("format") == CACHE_FORMAT and doc.get("key") == key):
            return None
        Hl, hl = doc["H"], doc["h"]
        if not (isinstance(Hl, list) and isinstance(hl, list) and 0 < len(Hl) == len(hl) <= MAX_CACHED_ROWS):
            return None
        n = len(Hl[0]) if isinstance(Hl[0], list) else -1
        if n < 1 or (n_states is not None and n != n_states):
            return None
        if not all(isinstance(row, list) and len(row) == n for row in Hl):
            return None
        if not all(type(v) in (float, int) for row in Hl for v in row) or not all(type(v) in (float, int) for v in hl):
            return None  # (bool, strings, null, nested lists: not numbers)
        H, h = np.array(Hl, dtype=np.float64), np.array(hl, dtype=np.float64)
        if not (np.isfinite(H).all() and np.isfinite(h).all() and (h > 0).all()):
            return None
        if doc.get("digest") != _digest(H, h):
            return None
        ints = [doc["k_star"], doc["n_inequalities_before"], doc["n_inequalities_after"]]
        if not all(type(v) is int and v >= 0 for v in ints) or ints[2] != len(hl):
            return None
        seconds = doc["seconds"]
        if type(seconds) not in (float, int) or not math.isfinite(seconds):
            return None
    except (KeyError, TypeError, ValueError, OverflowError):
        return None
    return TerminalSet(H, h, ints[0], ints[1], ints[2], float(seconds), {"cached": True, "key": key})


def cached_terminal_set(folder: Path, key: str, compute, n_states: int | None = None, verify=None) -> TerminalSet:
    """The set of ``<folder>/xf-<key>.json`` if it is intact (:func:`read_cache_entry`) and, given
    ``verify`` (set -> why it is wrong, or ""), is the set the design defines; else ``compute()`` it
    and keep it there (atomically, never through a link). A cache that cannot be written (its folder
    is a file, a link, read-only) costs the caching, never the set: ``info["cache_error"]`` says why."""
    from quadpend.core import fsio

    entry = folder / f"xf-{key}.json"
    xf = read_cache_entry(entry, key, n_states)
    if xf is not None and (verify is None or not verify(xf)):
        return xf
    xf = compute()
    xf.info.update(cached=False, key=key)
    doc = {
        "format": CACHE_FORMAT,
        "key": key,
        "k_star": int(xf.k_star),
        "n_inequalities_before": int(xf.n_before),
        "n_inequalities_after": int(xf.n_after),
        "seconds": float(xf.seconds),
        "digest": _digest(xf.H, xf.h),
        "H": np.asarray(xf.H, float).tolist(),
        "h": np.asarray(xf.h, float).tolist(),
    }
    try:
        fsio.out_folder(folder.parent, folder.name, what="X_f cache folder")  # (neither may be a link)
        fsio.write_text(entry, json.dumps(doc))
    except OSError as e:
        xf.info["cache_error"] = str(e)
    return xf


# ---- a-posteriori checks -----------------------------------------------------------------------
def sample_set(xf: TerminalSet, rng: np.random.Generator, n_interior: int = 200, n_facet: int = 200) -> np.ndarray:
    """Points of X_f: hit-and-run samples inside, and points on facets (a ray from the Chebyshev
    centre to the boundary in a random direction ends on a facet)."""
    H, h = xf.H, xf.h
    n = H.shape[1]
    # Chebyshev centre (0 for these symmetric sets, but compute it)
    nrm = np.linalg.norm(H, axis=1)
    res = linprog(
        np.r_[np.zeros(n), -1.0], A_ub=np.c_[H, nrm], b_ub=h, bounds=[(None, None)] * n + [(0, None)], method="highs"
    )
    c = res.x[:n]
    pts = []
    x = c.copy()
    for _ in range(n_interior):
        d = rng.standard_normal(n)
        Hd = H @ d
        slack = h - H @ x
        with np.errstate(divide="ignore"):
            t_hi = np.min(np.where(Hd > 1e-14, slack / Hd, np.inf))
            t_lo = np.max(np.where(Hd < -1e-14, slack / Hd, -np.inf))
        x = x + rng.uniform(t_lo, t_hi) * d
        pts.append(x.copy())
    for _ in range(n_facet):
        d = rng.standard_normal(n)
        Hd = H @ d
        t = np.min(np.where(Hd > 1e-14, (h - H @ c) / Hd, np.inf))
        pts.append(c + t * d)
    return np.array(pts)


def aposteriori_checks(
    xf: TerminalSet,
    A_K: np.ndarray,
    K: np.ndarray,
    P: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    C: np.ndarray,
    b: np.ndarray,
    points: np.ndarray,
) -> dict:
    """Worst margins over ``points`` (negative or zero = the property holds):

    * ``invariance``: max_i (H A_K x - h)_i (A_K x stays in X_f);
    * ``constraints``: max (|C x| - b) (points are admissible, including u = -K x);
    * ``lyapunov``: max of V_f(A_K x) - V_f(x) + l(x, -K x) with V_f = x'Px, l = x'Qx + u'Ru
      (the paper's Fig 2 / Assumption 2.14; with the DARE P it holds with equality).
    """
    X = points.T
    inv = np.max(xf.H @ (A_K @ X) - xf.h[:, None])
    con = np.max(np.abs(C @ X) - b[:, None])
    U = -K @ X
    Xp = A_K @ X
    V = np.einsum("in,ij,jn->n", X, P, X)
    Vp = np.einsum("in,ij,jn->n", Xp, P, Xp)
    ell = np.einsum("in,ij,jn->n", X, Q, X) + np.einsum("in,ij,jn->n", U, R, U)
    lyap = Vp - V + ell
    scale = np.maximum(ell, 1e-300)
    return {
        "invariance": float(inv),
        "constraints": float(con),
        "lyapunov": float(np.max(lyap)),
        "lyapunov_relative": float(np.max(lyap / scale)),
        "n_points": int(points.shape[0]),
    }
