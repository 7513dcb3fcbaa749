"""The shared payload checks (runtime/checks.py): the JSON parser's fast path agrees with
``json.loads`` on what is an object and what it holds, and every other input is ``json``."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adacov.runtime.checks import Invalid, json_object

scalars = st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text()
values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(), inner),
    max_leaves=10,
)
objects = st.dictionaries(st.text(), values, max_size=6)
#: JSON's own whitespace around a document (RFC 8259: space, tab, line feed, carriage return)
blanks = st.text(alphabet=" \t\n\r", max_size=3)


def loads_or_none(payload: bytes) -> object:
    """The oracle: the standard library's verdict on a UTF-8 payload (None: not an object)."""
    try:
        data = json.loads(payload.decode())
    except (ValueError, UnicodeDecodeError, RecursionError):
        return None
    return data if isinstance(data, dict) else None


@settings(max_examples=200, deadline=None)
@given(obj=objects, before=blanks, after=blanks, indent=st.sampled_from([None, 0, 2]))
def test_an_object_reads_as_json_loads_reads_it(obj: dict, before: str, after: str, indent) -> None:  # type: ignore[no-untyped-def]
    payload = (before + json.dumps(obj, indent=indent) + after).encode()
    assert json_object(payload) == json.loads(payload)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=60) | objects.map(lambda o: json.dumps(o).encode() + b"x"))
def test_anything_else_is_rejected_as_json(payload: bytes) -> None:
    expected = loads_or_none(payload)
    if expected is None:
        with pytest.raises(Invalid) as err:
            json_object(payload)
        assert err.value.reason == "json"
    else:
        assert json_object(payload) == expected


@pytest.mark.parametrize(
    "payload",
    [
        b'{"a": 1} {"b": 2}',
        b'{"a": 1}\x0b',
        b'{"a": 1}\xc2\xa0',
        b"{",
        b"",
        b"[1]",
        b"1",
        b"\xff{}",
    ],
)
def test_extra_data_truncation_and_non_objects_are_json(payload: bytes) -> None:
    with pytest.raises(Invalid) as err:
        json_object(payload)
    assert err.value.reason == "json"
