"""The Hampel identifier behind ``suspects``: its median against numpy's, a liar flagged."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from adacov.runtime.suspects import DisagreementMonitor, column_median, outlier_fractions


@settings(max_examples=200, deadline=None)
@given(
    arrays(
        np.float64,
        st.tuples(st.integers(1, 30), st.integers(1, 8)),
        elements=st.floats(-1e6, 1e6, allow_nan=False),
    )
)
def test_column_median_is_numpys_median_bit_for_bit(A: np.ndarray) -> None:
    np.testing.assert_array_equal(column_median(A), np.median(A, axis=0))


def test_a_peer_far_from_the_others_is_flagged_and_becomes_a_suspect() -> None:
    rng = np.random.default_rng(3)
    own = np.full(16, 2.0)
    peers = {f"r{i}": 2.0 + 0.01 * rng.standard_normal(16) for i in range(6)}
    peers["liar"] = np.full(16, 9.0)
    fractions = outlier_fractions(own, peers, floor=0.1)
    assert fractions["liar"] == 1.0
    assert max(v for k, v in fractions.items() if k != "liar") == 0.0
    monitor = DisagreementMonitor(suspect_after_s=2.0, floor=0.1)
    for k in range(50):  # 5 s at 10 Hz
        monitor.update(0.1 * k, own, peers)
    assert monitor.suspects == ("liar",)
