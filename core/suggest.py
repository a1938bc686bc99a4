"""'Did you mean' for a misspelt name: the closest of the names that would work."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


def closest(word: str, candidates: Iterable[str], cutoff: float = 0.6) -> str | None:
    """The candidate closest to ``word`` (difflib's ratio at least ``cutoff``), or None."""
    if not isinstance(word, str):
        return None
    pool = [c for c in candidates if isinstance(c, str)]
    got = difflib.get_close_matches(word, pool, n=1, cutoff=cutoff)
    if not got:  # a different case is a near miss too ("Duration_S")
        lower = {c.lower(): c for c in pool}
        got = difflib.get_close_matches(word.lower(), list(lower), n=1, cutoff=cutoff)
        got = [lower[g] for g in got]
    return got[0] if got else None


def did_you_mean(word: str, candidates: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest candidate, or ``""``."""
    best = closest(word, candidates)
    return f" (did you mean {best!r}?)" if best is not None and best != word else ""
