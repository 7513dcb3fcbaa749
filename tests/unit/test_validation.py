"""Received states against physical bounds (runtime/validation.py): mutated payloads never get in
out of range, nothing raises, and the seq rule cannot lock a real robot out."""

from __future__ import annotations

import json
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from adacov.runtime.messages import StateMsg, encode_state, state_key
from adacov.runtime.validation import SEQ_LIMIT, StateLimits, StateValidator

M = 4
BOX = (-0.1, -0.1, 1.1, 1.1)
LIMITS = StateLimits(M, BOX, a_min=0.1, a_max=10.0, v_max_m_s=0.8, omega_max_rad_s=3.0)
MODES = {"paused", "running", "stopped", "estop", "fault"}
KEY = state_key("f", "r1")


def msg(seq: int = 1, **kw: object) -> StateMsg:
    base: dict = dict(
        robot="r1",
        seq=seq,
        stamp_s=1.7e9,
        pose=(0.5, 0.5, 0.1),
        velocity=(0.1, -0.2),
        a_hat=(0.1, 0.2, 9.9, 10.0),
        centroid=(0.4, 0.6),
        rho=0.1,
        alpha=0.2,
        theta=-3.5,  # continued across -pi
        mode="running",
        neighbours=("r2",),
        peers=1,
    )
    return StateMsg(**{**base, **kw})


def validator(**kw: object) -> StateValidator:
    return StateValidator("f", M, (0, 0, 1, 1), limits=LIMITS, **kw)  # type: ignore[arg-type]


def within_physical_bounds(m: StateMsg) -> bool:
    """The oracle, written out field by field from docs/protocol.md's table."""
    x0, y0, x1, y1 = BOX
    angles = (m.pose[2], m.alpha)
    numbers = (*m.pose, *m.velocity, *m.a_hat, *m.centroid, m.rho, m.alpha, m.theta, m.stamp_s)
    return (
        all(math.isfinite(v) for v in numbers)
        and x0 <= m.pose[0] <= x1
        and y0 <= m.pose[1] <= y1
        and x0 <= m.centroid[0] <= x1
        and y0 <= m.centroid[1] <= y1
        and abs(m.velocity[0]) <= 0.8
        and abs(m.velocity[1]) <= 3.0
        and all(0.1 <= a <= 10.0 for a in m.a_hat)
        and len(m.a_hat) == M
        and 0 <= m.rho <= math.hypot(1.2, 1.2)
        and all(abs(x) <= math.pi + 1e-9 for x in angles)
        and abs(m.theta) < 1e6
        and type(m.seq) is int
        and 0 <= m.seq < 2**53
        and m.mode in MODES
        and len(m.neighbours) <= 64
        and all(type(n) is str and len(n) <= 64 for n in m.neighbours)
        and all(type(c) is int and c >= 0 for c in m.rejected.values())
        and 0 <= m.peers <= 256
    )


def test_a_valid_state_passes_and_each_bound_is_enforced() -> None:
    assert validator().validate(KEY, encode_state("f", msg())) is not None
    cases = {
        "estimate": [msg(a_hat=(0.1, 0.2, 0.3, 10.5)), msg(a_hat=(0.05, 1, 1, 1))],
        "bounds": [msg(pose=(1.2, 0.5, 0.0)), msg(centroid=(0.5, -0.2))],
        "range": [
            msg(velocity=(0.81, 0.0)),
            msg(velocity=(0.0, -3.1)),
            msg(rho=-0.01),
            msg(rho=2.0),
            msg(alpha=3.2),
            msg(pose=(0.5, 0.5, -4.0)),
            msg(seq=2**53),
            msg(seq=-1),
            msg(mode="dancing"),
            msg(neighbours=tuple(f"r{i}" for i in range(65))),
            msg(peers=10_000),
            msg(rejected={"json": -3}),
        ],
    }
    for reason, bad in cases.items():
        for m in bad:
            v = validator()
            assert v.validate(KEY, encode_state("f", m)) is None, m
            assert v.rejected == {reason: 1}, (m, v.rejected)


def test_oversized_payloads_are_dropped_before_decoding() -> None:
    v = validator(max_payload_bytes=2048)
    huge = json.dumps({**json.loads(encode_state("f", msg())), "pad": "x" * 4096}).encode()
    assert v.validate(KEY, huge) is None and v.rejected == {"size": 1}
    assert v.validate(KEY, b"[" * 100_000) is None  # deep nesting: also just too big
    assert v.rejected == {"size": 2}
    assert validator().validate(KEY, b"[" * 60_000) is None  # under the limit: a json error


def test_a_forged_seq_jump_cannot_lock_the_real_robot_out() -> None:
    v = validator(seq_window=100)
    for seq in range(1, 6):
        assert v.validate(KEY, encode_state("f", msg(seq=seq))) is not None
    assert v.validate(KEY, encode_state("f", msg(seq=10**12))) is None  # forged, not adopted
    assert v.validate(KEY, encode_state("f", msg(seq=6))) is not None  # the real one goes on
    assert v.validate(KEY, encode_state("f", msg(seq=7))) is not None
    # a real gap longer than the window (lost states) costs one state, not the robot
    assert v.validate(KEY, encode_state("f", msg(seq=500))) is None
    assert v.validate(KEY, encode_state("f", msg(seq=501))) is not None
    # a replayed old state is dropped and does not move the floor
    assert v.validate(KEY, encode_state("f", msg(seq=3))) is None
    assert v.validate(KEY, encode_state("f", msg(seq=502))) is not None
    assert v.rejected == {"seq": 3}


finite = st.floats(allow_nan=True, allow_infinity=True, width=64)
json_leaf = (
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | finite
    | st.text(max_size=70)
    | st.sampled_from(["running", "fault", "r2", "", "NaN"])
)
json_value = st.recursive(
    json_leaf,
    lambda inner: st.lists(inner, max_size=70) | st.dictionaries(st.text(max_size=6), inner),
    max_leaves=80,
)


def good() -> dict:
    return json.loads(encode_state("f", msg()))


@settings(max_examples=400, deadline=None)
@given(
    st.lists(
        st.tuples(st.sampled_from(sorted(good()) + ["extra"]), json_value), min_size=1, max_size=4
    ),
    st.lists(finite, min_size=M, max_size=M) | st.none(),
)
def test_mutated_payloads_are_never_accepted_out_of_range(
    changes: list[tuple[str, object]], a_hat: list[float] | None
) -> None:
    body = good()
    for field, value in changes:
        body[field] = value
    if a_hat is not None:
        body["a_hat"] = a_hat
    try:
        payload = json.dumps(body).encode()
    except (ValueError, OverflowError):
        return
    v = validator()
    out = v.validate(KEY, payload)  # never raises
    if out is None:
        assert sum(v.rejected.values()) == 1
    else:
        assert within_physical_bounds(out), out


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300), st.integers(0, 2000))
def test_random_and_cut_payloads_never_raise(junk: bytes, cut: int) -> None:
    v = validator()
    assert v.validate(KEY, junk) is None
    whole = encode_state("f", msg())
    out = v.validate(KEY, whole[:cut] + junk)
    assert out is None or within_physical_bounds(out)


def test_in_process_messages_get_the_same_range_checks() -> None:
    v = validator()
    assert v.validate(KEY, msg(a_hat=(1.0, 1.0, 1.0, math.nan))) is None
    assert v.validate(KEY, msg(a_hat=(1.0, 1.0, 1.0, 1e300))) is None
    assert v.validate(KEY, msg(velocity=(math.inf, 0.0))) is None
    ok = msg(seq=9)
    assert v.validate(KEY, ok) is ok
    other = StateValidator("f", M, (0, 0, 1, 1), limits=StateLimits(M, BOX, a_max=0.5))
    assert other.validate(KEY, ok) is None  # another receiver's limits: checked again
    assert v.rejected == {"estimate": 2, "range": 1} and other.rejected == {"estimate": 1}


def test_seq_limit_is_the_float_safe_integer_range() -> None:
    assert SEQ_LIMIT == 2**53
    v = validator()
    assert v.validate(KEY, encode_state("f", msg(seq=2**53 - 1))) is not None
    digits = json.dumps({**good(), "seq": "x"}).replace('"x"', "9" * 5000).encode()
    assert v.validate(KEY, digits) is None  # a 5000-digit seq: counted, not raised
