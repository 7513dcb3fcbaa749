"""Peers whose estimate keeps disagreeing with the fleet's (docs/algorithm.md, robust consensus).

Each tick, per entry of a_hat, the median and the scaled median absolute deviation of every fresh
estimate (this robot's own included) are taken; a peer's entry is an outlier when it lies more
than ``HAMPEL_K`` scales from the median (the Hampel identifier). A peer with outliers in more
than half of its entries for ``suspect_after_s`` becomes a suspect, and stops being one once it
has agreed for as long. The trimmed consensus already bounds what it can do; this names it.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: outlier threshold in scaled MADs (Hampel identifier; 1.4826 MAD estimates sigma of a normal)
HAMPEL_K = 3.0
MAD_TO_SIGMA = 1.4826
#: the scale never drops below this fraction of |median| (+ ``floor`` absolute): a fleet whose
#: estimates agree exactly (all at beta) must not flag every rounding-level difference
SCALE_FLOOR_REL = 0.1
#: a peer is disagreeing this tick when more than this fraction of its entries are outliers
OUTLIER_FRACTION = 0.5
#: fewer estimates than this give no meaningful median
MIN_ESTIMATES = 3
#: the estimates are compared this often (s): a suspect takes seconds to establish anyway
SAMPLE_PERIOD_S = 0.5


def column_median(A: FloatArray) -> FloatArray:
    """np.median(A, axis=0), the same numbers (the middle of the sorted column, or the mean of
    the middle two) at a third of its cost on a fleet-sized array; A finite."""
    S = np.sort(A, axis=0)
    half = S.shape[0] // 2
    if S.shape[0] % 2:
        return np.array(S[half], dtype=np.float64)
    return np.asarray((S[half - 1] + S[half]) / 2.0, dtype=np.float64)


def outlier_fractions(
    own: FloatArray, peers: Mapping[str, FloatArray], floor: float
) -> dict[str, float]:
    """Per peer, the fraction of a_hat entries that the Hampel identifier flags."""
    if len(peers) + 1 < MIN_ESTIMATES:
        return {}
    names = list(peers)
    A = np.vstack([own, *(peers[n] for n in names)])
    med = column_median(A)
    mad = column_median(np.abs(A - med))
    scale = np.maximum(MAD_TO_SIGMA * mad, SCALE_FLOOR_REL * np.abs(med) + floor)
    flagged = np.abs(A[1:] - med) > HAMPEL_K * scale
    return dict(zip(names, flagged.mean(axis=1).tolist(), strict=True))


class DisagreementMonitor:
    """Tracks, per peer, since when it has been disagreeing (or agreeing); ``suspects`` is the
    sorted tuple of current suspects. ``floor`` is an absolute scale floor (the estimate's
    lower bound beta is a natural one)."""

    def __init__(self, suspect_after_s: float, floor: float) -> None:
        self.suspect_after_s = suspect_after_s
        self.floor = floor
        self._since: dict[str, tuple[bool, float]] = {}  # peer -> (disagreeing, since when)
        self._suspects: set[str] = set()
        self._sampled: float | None = None
        self.suspects: tuple[str, ...] = ()

    def due(self, now: float) -> bool:
        """Whether ``update`` at ``now`` would compare (once every ``SAMPLE_PERIOD_S``): the
        caller can skip gathering the peers' estimates in between."""
        return self._sampled is None or now - self._sampled >= SAMPLE_PERIOD_S - 1e-9

    def update(self, now: float, own: FloatArray, peers: Mapping[str, FloatArray]) -> None:
        """Compare the estimates, at most every ``SAMPLE_PERIOD_S``."""
        if not self.due(now):
            return
        self._sampled = now
        fractions = outlier_fractions(own, peers, self.floor)
        for name in [n for n in self._since if n not in peers]:  # gone: forget it
            del self._since[name]
            self._suspects.discard(name)
        for name, fraction in fractions.items():
            self._observe(name, fraction > OUTLIER_FRACTION, now)
        self.suspects = tuple(sorted(self._suspects))

    def _observe(self, name: str, disagreeing: bool, now: float) -> None:
        state, since = self._since.get(name, (disagreeing, now))
        if state != disagreeing:
            state, since = disagreeing, now
        self._since[name] = (state, since)
        if now - since >= self.suspect_after_s:
            if disagreeing:
                self._suspects.add(name)
            else:
                self._suspects.discard(name)
