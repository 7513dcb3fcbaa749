"""The MCAP recorder: round trip, readable when cut anywhere, bounded loss at every moment."""

from __future__ import annotations

import json
import math
import re
import struct
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from shapely.geometry import Polygon

from adacov.runtime.coverage_config import parse_region
from adacov.runtime.messages import StateMsg, encode_state, state_key
from adacov.runtime.schema import STATE_SCHEMA
from adacov.tools.record.mcap_io import (
    CONFIG_METADATA,
    McapRecorder,
    read_mcap,
    recorded_states,
)

FLEET = "lab"


def make_state(robot: str, seq: int, m: int = 4) -> StateMsg:
    return StateMsg(
        robot=robot,
        seq=seq,
        stamp_s=1000.0 + seq * 0.1,
        pose=(0.5 + 0.01 * seq, 1.0, 0.25),
        velocity=(0.1, -0.2),
        a_hat=tuple(0.1 + 0.01 * j + 0.001 * seq for j in range(m)),
        centroid=(0.7, 1.1),
        rho=0.2,
        alpha=-0.3,
        theta=0.4,
        mode="running",
        neighbours=("r2",),
        fingerprint="0123456789abcdef",
        loop={"period_p50_ms": 100.0, "period_p99_ms": 103.5, "overruns": 0, "missed": 1},
        battery_v=12.9,
        rejected={"seq": 2},
        phi_meas=1.5,
        peers=1,
    )


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def record(
    path: Path, n: int, robots: tuple[str, ...] = ("r1", "r2")
) -> list[tuple[float, str, bytes]]:
    clock = FakeClock()
    sent = []
    with McapRecorder(
        path, clock=clock, fsync=False, metadata={CONFIG_METADATA: {"fleet": FLEET}}
    ) as rec:
        for seq in range(n):
            clock.t = seq * 0.1
            for r in robots:
                item = (
                    1.7e9 + clock.t,
                    state_key(FLEET, r),
                    encode_state(FLEET, make_state(r, seq)),
                )
                rec.write(*item)
                sent.append(item)
    return sent


def test_round_trip_through_our_reader_and_mcaps(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sent = record(path, 30)
    got = read_mcap(path)
    assert not got.truncated
    assert [(m.key, m.payload) for m in got.messages] == [(k, p) for _, k, p in sent]
    assert [m.recv_time_s for m in got.messages] == pytest.approx([t for t, _, _ in sent], abs=1e-6)
    assert [m.sequence for m in got.messages[:4]] == [0, 0, 1, 1]
    assert got.metadata[CONFIG_METADATA] == {"fleet": FLEET}
    with open(path, "rb") as f:  # the mcap library's own (seeking, summary-based) reader
        reader = make_reader(f)
        rows = list(reader.iter_messages())
        summary = reader.get_summary()
    assert len(rows) == len(sent)
    schema, channel, _ = rows[0]
    assert schema is not None and schema.name == "adacov/state/1"
    assert schema.encoding == "jsonschema" and json.loads(schema.data)["$id"] == "adacov/state/1"
    assert channel.message_encoding == "json" and channel.topic == state_key(FLEET, "r1")
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == len(sent)


def test_commands_are_recorded_under_their_own_schema(tmp_path: Path) -> None:
    from adacov.runtime.commands import CommandMsg, encode_command
    from adacov.runtime.messages import cmd_key

    path = tmp_path / "cmd.mcap"
    with McapRecorder(path, fsync=False) as rec:
        rec.write(1.0, cmd_key(FLEET), encode_command(FLEET, CommandMsg("estop", seq=7)))
        rec.write(1.1, state_key(FLEET, "r1"), encode_state(FLEET, make_state("r1", 1)))
    got = read_mcap(path).messages
    assert [(m.schema, m.sequence) for m in got] == [("adacov/cmd/1", 7), ("adacov/state/1", 1)]
    assert [s.robot for _, s in recorded_states(read_mcap(path))] == ["r1"]


def test_a_rogue_first_payload_does_not_hide_the_fleet(tmp_path: Path) -> None:
    path = tmp_path / "rogue.mcap"
    key = state_key(FLEET, "r1")
    with McapRecorder(path, fsync=False) as rec:
        rec.write(0.5, key, encode_state(FLEET, make_state("r1", 99, m=1)).replace(b"r1", b"r9"))
        rec.write(0.6, key, b"[1, 2")
        for seq in range(3):
            rec.write(1.0 + seq, key, encode_state(FLEET, make_state("r1", seq)))
    assert [(s.robot, s.seq) for _, s in recorded_states(read_mcap(path))] == [
        ("r1", 0),
        ("r1", 1),
        ("r1", 2),
    ]


def test_recorded_states_decode_back_to_the_messages(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    record(path, 5)
    states = recorded_states(read_mcap(path))
    assert [(s.robot, s.seq) for _, s in states] == [(r, i) for i in range(5) for r in ("r1", "r2")]
    got, sent = states[3][1], make_state("r2", 1)
    assert got == sent  # every field exactly, a_hat too


def test_a_file_cut_anywhere_reads_a_prefix_of_complete_messages(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sent = record(path, 12)
    data = path.read_bytes()
    cut_path = tmp_path / "cut.mcap"
    for cut in range(0, len(data), 97):
        cut_path.write_bytes(data[:cut])
        got = read_mcap(cut_path)
        assert got.truncated
        n = len(got.messages)
        assert [(m.key, m.payload) for m in got.messages] == [(k, p) for _, k, p in sent[:n]]
        for m in got.messages:
            json.loads(m.payload)  # no half-written payload gets through
    assert len(read_mcap(cut_path).messages) >= len(sent) - 1


def test_a_cut_file_reads_like_mcaps_own_streaming_reader(tmp_path: Path) -> None:
    import io

    from mcap.exceptions import EndOfFile
    from mcap.reader import NonSeekingReader

    path = tmp_path / "run.mcap"
    record(path, 8)
    data = path.read_bytes()
    for cut in range(200, len(data) - 200, 331):
        theirs = []
        with pytest.raises(
            (EndOfFile, struct.error)
        ):  # the library's streaming reader reaches the cut...
            for _, channel, msg in NonSeekingReader(io.BytesIO(data[:cut])).iter_messages(
                log_time_order=False
            ):
                theirs.append((channel.topic, bytes(msg.data)))
        (tmp_path / "cut.mcap").write_bytes(data[:cut])
        ours = [(m.key, m.payload) for m in read_mcap(tmp_path / "cut.mcap").messages]
        # ...after the same messages, except that it may also hand out the one cut in half
        assert ours == theirs or (ours == theirs[:-1] and not _is_json(theirs[-1][1]))


def _is_json(payload: bytes) -> bool:
    try:
        json.loads(payload)
    except ValueError:
        return False
    return True


def test_the_unflushed_tail_is_never_older_than_flush_s(tmp_path: Path) -> None:
    """What a SIGKILL would leave on disk, checked at every write: all but the last flush_s."""
    path = tmp_path / "live.mcap"
    clock = FakeClock()
    rec = McapRecorder(path, clock=clock, flush_s=0.5, fsync=False)
    rec.open()
    written: list[float] = []
    for i in range(60):  # 10 Hz for 6 s, one small message at a time
        clock.t = i * 0.1
        rec.write(clock.t, state_key(FLEET, "r1"), encode_state(FLEET, make_state("r1", i)))
        written.append(clock.t)
        on_disk = read_mcap(path)  # the file as another process sees it right now
        assert on_disk.truncated
        assert len(on_disk.messages) >= sum(1 for t in written if t <= clock.t - 0.5)
    rec.close()
    assert len(read_mcap(path).messages) == 60


def test_flush_period_over_one_second_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="one second"):
        McapRecorder(tmp_path / "x.mcap", flush_s=2.0)


def conforms(value: Any, schema: dict[str, Any]) -> bool:
    """The subset of JSON Schema that the state schema uses, checked independently."""
    if "const" in schema and value != schema["const"]:
        return False
    if "enum" in schema and value not in schema["enum"]:
        return False
    types = schema.get("type")
    if types is not None:
        names = [types] if isinstance(types, str) else types
        py = {
            "object": dict,
            "array": list,
            "string": str,
            "integer": int,
            "number": (int, float),
            "null": type(None),
            "boolean": bool,
        }
        if not any(
            isinstance(value, py[t]) and (t == "boolean") == isinstance(value, bool) for t in names
        ):
            return False
    if isinstance(value, dict):
        if any(k not in value for k in schema.get("required", [])):
            return False
        props = schema.get("properties", {})
        extra = schema.get("additionalProperties")
        for k, v in value.items():
            sub = props.get(k, extra if isinstance(extra, dict) else None)
            if sub is not None and not conforms(v, sub):
                return False
    if isinstance(value, list):
        if not schema.get("minItems", 0) <= len(value) <= schema.get("maxItems", len(value)):
            return False
        if "items" in schema and not all(conforms(v, schema["items"]) for v in value):
            return False
    if "pattern" in schema and not re.fullmatch(schema["pattern"].strip("^$"), value):
        return False
    return not ("minimum" in schema and value < schema["minimum"])


def test_encoded_states_conform_to_the_registered_schema() -> None:
    good = json.loads(encode_state(FLEET, make_state("r1", 3)))
    assert conforms(good, STATE_SCHEMA)
    assert set(good) <= set(STATE_SCHEMA["properties"])  # every field is described
    for field, bad in (("pose", [1.0, 2.0]), ("seq", -1), ("mode", "flying"), ("robot", "a/b")):
        assert not conforms({**good, field: bad}, STATE_SCHEMA), field


def test_foxglove_scene_has_region_cells_robots_and_centroids() -> None:
    from adacov.tools.record.foxglove import LOST, scene_entities

    region = parse_region([[0, 0], [4, 0], [4, 3], [0, 3]])
    states = {
        "r1": replace(make_state("r1", 1), pose=(1.0, 1.0, 0.5), centroid=(1.2, 1.1)),
        "r2": replace(make_state("r2", 1), pose=(3.0, 2.0, -1.0), mode="estop"),
        "r3": replace(make_state("r3", 1), pose=(2.0, 2.5, 0.0)),
    }
    ents = {e.id: e for e in scene_entities(states, region, lost=frozenset({"r3"}))}
    assert sorted(ents) == [
        "cell/r1",
        "cell/r2",
        "centroid/r1",
        "centroid/r2",
        "region",
        "robot/r1",
        "robot/r2",
        "robot/r3",
    ]
    cells = [Polygon(ents[f"cell/{r}"].points) for r in ("r1", "r2")]
    assert sum(c.area for c in cells) == pytest.approx(12.0)  # the live robots' cells tile the
    # region (shapely as the oracle); the lost one has none
    assert ents["cell/r1"].points[0] == ents["cell/r1"].points[-1]  # closed outline
    assert ents["robot/r1"].pose == (1.0, 1.0, 0.5) and ents["centroid/r1"].pose[:2] == (1.2, 1.1)
    assert ents["robot/r2"].color[0] > 0.8 and "estop" in ents["robot/r2"].text
    assert ents["robot/r3"].color == LOST and "lost" in ents["robot/r3"].text


@pytest.mark.parametrize("psi", [0.0, 1.2, -2.5, math.pi])
def test_heading_quaternion_turns_the_x_axis_to_the_heading(psi: float) -> None:
    from adacov.tools.record.foxglove import heading_quaternion

    x, y, z, w = heading_quaternion(psi)
    # v' = q v q*, for v = (1, 0, 0): the arrow's +x axis after rotation (standard formula)
    v = (1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y))
    assert v == pytest.approx((math.cos(psi), math.sin(psi), 0.0), abs=1e-12)


def test_foxglove_scene_update_encodes_every_entity() -> None:
    pytest.importorskip("foxglove")
    from adacov.tools.record.foxglove import scene_entities, to_scene_update

    region = parse_region([[0, 0], [4, 0], [4, 3], [0, 3]])
    states = {r: replace(make_state(r, 1), pose=(1.0 + i, 2.0, 1.2)) for i, r in enumerate("ab")}
    ents = scene_entities(states, region)
    update = to_scene_update(ents, 1700000000.25)
    assert update.get_schema().name == "foxglove.SceneUpdate"
    wire = update.encode()
    for e in ents:  # protobuf keeps strings as UTF-8 bytes: every id and label is on the wire
        assert e.id.encode() in wire and e.text.encode() in wire


def test_missing_foxglove_sdk_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from adacov.tools.record.foxglove import require_foxglove

    monkeypatch.setitem(sys.modules, "foxglove", None)  # what an absent package looks like
    with pytest.raises(ImportError, match=r"pip install 'adacov\[foxglove\]'"):
        require_foxglove()
