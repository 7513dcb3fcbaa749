"""Wire schema: round trips, every validation reason of docs/protocol.md counted, never raised."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adacov.runtime.bus import key_matches
from adacov.runtime.commands import COMMANDS, CommandMsg, CommandValidator, encode_command
from adacov.runtime.messages import (
    SCHEMA_STATE,
    StateMsg,
    alive_expr,
    alive_key,
    cmd_expr,
    cmd_key,
    encode_state,
    state_expr,
    state_key,
)
from adacov.runtime.validation import StateValidator

M = 4
BOUNDS = (0.0, 0.0, 1.0, 1.0)


def msg(robot: str = "r1", seq: int = 1, **kw: object) -> StateMsg:
    base: dict = dict(
        robot=robot,
        seq=seq,
        stamp_s=12.5,
        pose=(0.5, 0.5, 0.1),
        velocity=(0.1, -0.2),
        a_hat=(0.1, 0.2, 0.3, 0.4),
        centroid=(0.4, 0.6),
        rho=0.1,
        alpha=0.2,
        theta=-0.3,
        mode="running",
        neighbours=("r2",),
        fingerprint="abcd",
        loop={"period_p50_ms": 100.0},
        battery_v=13.0,
        rejected={"json": 1},
        phi_meas=1.5,
        peers=2,
    )
    base.update(kw)
    return StateMsg(**base)


def validator(**kw: object) -> StateValidator:
    return StateValidator("f", M, BOUNDS, margin_m=0.1, fingerprint="abcd", **kw)  # type: ignore


def raw(data: dict) -> bytes:
    return json.dumps(data).encode()


def good() -> dict:
    return json.loads(encode_state("f", msg()))


def test_keys_and_expressions_match() -> None:
    assert state_key("f", "r1") == "adacov/f/state/r1"
    assert key_matches(state_expr("f"), state_key("f", "r1"))
    assert key_matches(alive_expr("f"), alive_key("f", "r9"))
    assert key_matches(cmd_expr("f"), cmd_key("f"))
    assert key_matches(cmd_expr("f"), cmd_key("f", "r2"))
    assert not key_matches(state_expr("f"), state_key("g", "r1"))


def test_state_round_trip() -> None:
    m = msg()
    payload = encode_state("f", m)
    data = json.loads(payload)
    assert data["schema"] == SCHEMA_STATE and data["fleet"] == "f"
    out = validator().validate(state_key("f", "r1"), payload)
    assert out == m
    assert out is not None and out.a_hat_array.tolist() == list(m.a_hat)
    assert not out.a_hat_array.flags.writeable


def _doc_section(heading: str) -> str:
    text = (Path(__file__).parents[2] / "docs" / "protocol.md").read_text()
    return text.split(heading, 1)[1].split("\n## ", 1)[0]


def _documented_fields(heading: str) -> list[str]:
    """The field names of docs/protocol.md's table under ``heading`` (the wire's oracle)."""
    section = _doc_section(heading)
    names = re.findall(r"^\| ((?:`\w+`(?:, )?)+) \|", section, flags=re.M)
    return [n for row in names for n in re.findall(r"`(\w+)`", row)]


def test_state_wire_keys_are_the_documented_ones() -> None:
    # the Python attribute is stamp_s; the wire key stays "stamp" (docs/protocol.md)
    data = json.loads(encode_state("f", msg()))
    assert list(data) == _documented_fields("## State message")
    assert data["stamp"] == 12.5


def test_command_wire_keys_are_the_documented_ones() -> None:
    cmd = CommandMsg("estop", "r3", sender="op", seq=2, stamp_s=3.0)
    data = json.loads(encode_command("f", cmd))
    example = re.search(r"```json\n(.*?)```", _doc_section("## Command message"), flags=re.S)
    assert example is not None and set(data) == set(json.loads(example[1]))
    assert data["stamp"] == 3.0


@pytest.mark.parametrize(
    ("mutate", "reason"),
    [
        (lambda d: b"{not json", "json"),
        (lambda d: b"\xff\xfe", "json"),
        (lambda d: raw([1, 2]), "json"),
        (lambda d: raw({**d, "schema": "adacov/state/0"}), "schema"),
        (lambda d: raw({**d, "fleet": "other"}), "fleet"),
        (lambda d: raw({**d, "robot": "r/2"}), "id"),
        (lambda d: raw({**d, "seq": "3"}), "type"),
        (lambda d: raw({k: v for k, v in d.items() if k != "pose"}), "type"),
        (lambda d: raw({**d, "rho": True}), "type"),
        (lambda d: json.dumps({**d, "rho": math.nan}).encode(), "nonfinite"),
        (lambda d: json.dumps({**d, "a_hat": [0.1, math.inf, 0, 0]}).encode(), "nonfinite"),
        (lambda d: raw({**d, "a_hat": [0.1, 0.2]}), "length"),
        (lambda d: raw({**d, "a_hat": [10**400, 0, 0, 0]}), "nonfinite"),
        (lambda d: raw({**d, "rho": 10**400}), "nonfinite"),
        (lambda d: raw({**d, "a_hat": [0.1, "0.2", 0, 0]}), "type"),
        (lambda d: raw({**d, "neighbours": "r2"}), "type"),
        (lambda d: raw({**d, "pose": [0.5, 0.5]}), "length"),
        (lambda d: raw({**d, "pose": [1.2, 0.5, 0.0]}), "bounds"),
        (lambda d: raw({**d, "centroid": [0.5, -0.2]}), "bounds"),
        (lambda d: raw({**d, "fingerprint": "ffff"}), "fingerprint"),
        (lambda d: raw({**d, "stall": 1}), "type"),
        (lambda d: raw({**d, "bumpers": 1.5}), "type"),
        (lambda d: raw({**d, "intervention": 3}), "type"),
        (lambda d: raw({**d, "safety": {"sonar": "2"}}), "type"),
        (lambda d: raw({**d, "safety": [1]}), "type"),
    ],
)
def test_bad_state_is_counted_by_reason(mutate, reason: str) -> None:  # type: ignore[no-untyped-def]
    v = validator()
    assert v.validate(state_key("f", "r1"), mutate(good())) is None
    assert v.rejected == {reason: 1}


def test_safety_fields_round_trip_and_default_when_absent() -> None:
    m = msg(stall=True, bumpers=0x0200, intervention="stall", safety={"stall": 2, "sonar": 1})
    assert validator().validate(state_key("f", "r1"), encode_state("f", m)) == m
    older = {k: v for k, v in good().items() if k not in ("stall", "bumpers", "safety")}
    out = validator().validate(state_key("f", "r1"), raw(older))
    assert out is not None and (out.stall, out.bumpers, out.safety) == (False, 0, {})


def test_key_must_match_robot_and_margin_allows_small_overshoot() -> None:
    v = validator()
    assert v.validate(state_key("f", "r2"), encode_state("f", msg())) is None
    assert v.rejected["key"] == 1
    inside_margin = encode_state("f", msg(pose=(1.05, -0.05, 0.0)))
    assert v.validate(state_key("f", "r1"), inside_margin) is not None


def test_foreign_fingerprint_is_reported() -> None:
    v = validator()
    v.validate(state_key("f", "r1"), encode_state("f", msg(fingerprint="ffff")))
    assert v.foreign == {"r1": "ffff"}
    v.validate(state_key("f", "r1"), encode_state("f", msg(seq=2)))
    assert v.foreign == {}


def test_seq_going_back_is_rejected_until_forgotten() -> None:
    v = validator()
    key = state_key("f", "r1")
    assert v.validate(key, encode_state("f", msg(seq=5))) is not None
    assert v.validate(key, encode_state("f", msg(seq=5))) is None
    assert v.validate(key, encode_state("f", msg(seq=3))) is None
    assert v.rejected["seq"] == 2
    assert v.validate(state_key("f", "r2"), encode_state("f", msg("r2", seq=0))) is not None
    v.forget("r1")  # r1's liveliness token went away: a restarted daemon counts from 0 again
    assert v.validate(key, encode_state("f", msg(seq=0))) is not None
    assert v.accepted == 3


def test_without_fingerprint_any_is_accepted() -> None:
    v = StateValidator("f", M, BOUNDS)
    assert v.validate(state_key("f", "r1"), encode_state("f", msg(fingerprint="zz"))) is not None


def test_non_bytes_payload_never_raises() -> None:
    v = validator()
    assert v.validate(state_key("f", "r1"), None) is None  # type: ignore[arg-type]
    assert sum(v.rejected.values()) == 1


def test_command_round_trip_and_reasons() -> None:
    v = CommandValidator("f")
    for c in COMMANDS:
        cmd = CommandMsg(command=c, target=None, sender="op", seq=1, stamp_s=2.0)
        assert v.validate(cmd_key("f"), encode_command("f", cmd)) == cmd
    one = CommandMsg(command="estop", target="r3", sender="op", seq=2, stamp_s=3.0)
    assert v.validate(cmd_key("f", "r3"), encode_command("f", one)) == one
    assert v.validate(cmd_key("f"), encode_command("f", one)) is None  # key/target mismatch
    assert v.validate(cmd_key("f"), encode_command("g", CommandMsg("stop"))) is None
    assert v.validate(cmd_key("f"), encode_command("f", CommandMsg("dance"))) is None
    assert v.validate(cmd_key("f"), b"[]") is None
    bad_schema = raw({"schema": "x", "fleet": "f", "command": "stop"})
    assert v.validate(cmd_key("f"), bad_schema) is None
    assert v.rejected == {"key": 1, "fleet": 1, "command": 1, "json": 1, "schema": 1}


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner),
    max_leaves=8,
)


@settings(max_examples=300, deadline=None)
@given(field=st.sampled_from(sorted(good())), value=json_values)
def test_any_field_value_never_raises(field: str, value: object) -> None:
    v = validator()
    payload = json.dumps({**good(), field: value}).encode()
    out = v.validate(state_key("f", "r1"), payload)
    assert (out is None) == (sum(v.rejected.values()) == 1)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_never_raise(data: bytes) -> None:
    v = validator()
    assert v.validate(state_key("f", "r1"), data) is None
    assert sum(v.rejected.values()) == 1
    c = CommandValidator("f")
    assert c.validate(cmd_key("f"), data) is None


def _raw_state(**extra: object) -> bytes:
    """A hand-written payload (not from encode_state) with the required fields only."""
    body = {
        "schema": SCHEMA_STATE, "fleet": "f", "robot": "r1", "seq": 1, "stamp": 1.0,
        "pose": [0.5, 0.5, 0.0], "velocity": [0.0, 0.0], "a_hat": [0.1] * M,
        "centroid": [0.5, 0.5], "rho": 0.0, "alpha": 0.0, "theta": 0.0, "mode": "running",
        "fingerprint": "abcd", **extra,
    }  # fmt: skip
    return json.dumps(body).encode()


def test_supervision_fields_default_when_absent_and_parse_when_present() -> None:
    old = validator().validate(state_key("f", "r1"), _raw_state())
    assert old is not None
    assert (old.holds, old.hold, old.link, old.shortfall, old.quorum) == ({}, None, "up", None, 0)
    payload = _raw_state(
        holds={"odometry": 2, "link": 1}, hold="link", link="down", shortfall=[0.3, 0.75],
        quorum=2,
    )  # fmt: skip
    new = validator().validate(state_key("f", "r1"), payload)
    assert new is not None
    assert new.holds == {"odometry": 2, "link": 1} and new.hold == "link" and new.link == "down"
    assert new.shortfall == (0.3, 0.75) and new.quorum == 2
    again = validator().validate(state_key("f", "r1"), encode_state("f", new))
    assert again is not None and again.shortfall == (0.3, 0.75) and again.holds == new.holds


@pytest.mark.parametrize(
    "extra, reason",
    [
        ({"holds": [1]}, "type"),
        ({"holds": {"odometry": 1.5}}, "type"),
        ({"hold": 3}, "type"),
        ({"shortfall": [0.3]}, "length"),
        ({"shortfall": [0.3, math.inf]}, "nonfinite"),
        ({"quorum": "2"}, "type"),
    ],
)
def test_bad_supervision_fields_are_rejected_by_reason(extra: dict, reason: str) -> None:
    v = validator()
    assert v.validate(state_key("f", "r1"), _raw_state(**extra)) is None
    assert v.rejected == {reason: 1}
