"""Any file given as a config is one ConfigError line: binary, non-UTF-8, deep, huge, duplicated."""

from __future__ import annotations

import inspect
from pathlib import Path

import pytest

from adacov import drivers
from adacov.runtime.config import ConfigError, driver_options, load_yaml
from adacov.runtime.driver_ranges import rule_for
from adacov.runtime.yaml_strict import (
    MAX_ALIASES,
    MAX_CONFIG_BYTES,
    MAX_DEPTH,
    MAX_EXPANDED_NODES,
)


def error_of(tmp_path: Path, content: bytes) -> ConfigError:
    path = tmp_path / "c.yaml"
    path.write_bytes(content)
    with pytest.raises(ConfigError) as err:
        load_yaml(path)
    assert "\n" not in str(err.value)
    return err.value


def test_binary_file(tmp_path: Path) -> None:
    err = error_of(tmp_path, b"fleet: lab\n\x00\x01\x02")
    assert err.path.endswith("c.yaml") and "NUL byte at offset 11" in str(err)


def test_non_utf8_names_the_line(tmp_path: Path) -> None:
    err = error_of(tmp_path, b"fleet: lab\nrobot: {id: caf\xe9}\n")
    assert "not UTF-8" in str(err) and "0xe9 on line 2" in str(err)


def test_huge_file_is_refused_before_parsing(tmp_path: Path) -> None:
    err = error_of(tmp_path, b"a: " + b"1" * MAX_CONFIG_BYTES)
    assert f"larger than {MAX_CONFIG_BYTES} bytes" in str(err)


@pytest.mark.parametrize("depth", [MAX_DEPTH + 1, 5000])
def test_deep_nesting_is_an_error_not_a_recursion(tmp_path: Path, depth: int) -> None:
    err = error_of(tmp_path, b"a: " + b"[" * depth + b"]" * depth)
    assert f"nested deeper than {MAX_DEPTH} levels" in str(err) and "line 1" in str(err)


def test_nesting_at_the_limit_loads(tmp_path: Path) -> None:
    path = tmp_path / "ok.yaml"
    path.write_text("a: " + "[" * (MAX_DEPTH - 1) + "]" * (MAX_DEPTH - 1))
    assert "a" in load_yaml(path)


def test_duplicate_key_names_its_path_and_both_lines(tmp_path: Path) -> None:
    text = b"fleet: lab\ncoverage:\n  dt: 0.1\n  limits: {v_m_s: 0.4}\n  dt: 0.2\n"
    err = error_of(tmp_path, text)
    assert err.path == "coverage.dt"
    assert "duplicate key (line 5, column 3; first at line 3)" in str(err)


def test_duplicate_inside_a_flow_mapping_in_a_list(tmp_path: Path) -> None:
    err = error_of(tmp_path, b"truth:\n  sources:\n    - {at: 0, at: 1}\n")
    assert err.path == "truth.sources[0].at"


def test_merge_keys_may_override(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    path.write_text("base: &b {v: 1, w: 2}\nover:\n  <<: *b\n  v: 3\n")
    assert load_yaml(path)["over"] == {"v": 3, "w": 2}


def laughs(levels: int, fan: int) -> bytes:
    """A "billion laughs" document: level k is ``fan`` aliases of level k-1, fan**levels leaves
    expanded from levels * fan aliases."""
    lines = [f"l0: &l0 [{', '.join(['lol'] * fan)}]"]
    lines += [f"l{k}: &l{k} [{', '.join([f'*l{k - 1}'] * fan)}]" for k in range(1, levels + 1)]
    return ("\n".join(lines) + "\n").encode()


def test_alias_bomb_under_the_alias_count_is_refused_by_its_expansion(tmp_path: Path) -> None:
    levels, fan = 7, 9  # 63 aliases, 9**7 = 4.8 million leaves
    assert levels * fan <= MAX_ALIASES and fan**levels > MAX_EXPANDED_NODES
    err = error_of(tmp_path, laughs(levels, fan))
    assert f"aliases expand to more than {MAX_EXPANDED_NODES} YAML nodes" in str(err)


def test_alias_chain_beyond_the_count_names_the_line(tmp_path: Path) -> None:
    # 2**40 leaves from 80 aliases: the count stops it while composing, at the first one too many
    err = error_of(tmp_path, laughs(40, 2))
    first_line_too_many = MAX_ALIASES // 2 + 1 + 1  # l0 is line 1; two aliases per line
    assert f"more than {MAX_ALIASES} aliases" in str(err)
    assert f"line {first_line_too_many}," in str(err)


def test_recursive_alias_is_refused(tmp_path: Path) -> None:
    err = error_of(tmp_path, b"a: &a {b: [1, *a]}\n")
    assert "alias inside its own anchor" in str(err)


def test_aliases_within_the_bounds_load_as_written(tmp_path: Path) -> None:
    path = tmp_path / "ok.yaml"
    path.write_bytes(laughs(3, 4))  # 12 aliases, 4**3 = 64 leaves
    value = load_yaml(path)["l3"]
    assert len(value) == 4 and all(len(x) == 4 and all(len(y) == 4 for y in x) for x in value)
    assert value[3][3][3] == ["lol"] * 4


def test_syntax_error_is_one_line_with_line_and_column(tmp_path: Path) -> None:
    err = error_of(tmp_path, b"fleet: lab\nbus:\n  bad: [\n")
    assert "invalid YAML: line 4, column 1:" in str(err)


def test_mapping_value_error_points_at_the_colon(tmp_path: Path) -> None:
    err = error_of(tmp_path, b"fleet: lab x: y\n")
    assert "line 1, column 13: mapping values are not allowed here" in str(err)


@pytest.mark.parametrize(
    ("text", "path"), [(b"1: x\n", "1"), (b"on: x\n", "on"), (b"a:\n  null: 1\n", "a.null")]
)
def test_keys_must_be_strings(tmp_path: Path, text: bytes, path: str) -> None:
    err = error_of(tmp_path, text)
    assert err.path == path and "keys must be strings" in str(err)


def test_integer_beyond_python_digits_limit(tmp_path: Path) -> None:
    err = error_of(tmp_path, b"a: " + b"9" * 5000 + b"\n")
    assert "invalid YAML value" in str(err)


@pytest.mark.parametrize(
    ("content", "words"),
    [
        (b"- a\n- b\n", "top level must be a mapping"),
        (b"!!python/object:os.system {}\n", "invalid YAML"),
    ],
)
def test_not_a_mapping_or_unsafe(tmp_path: Path, content: bytes, words: str) -> None:
    assert words in str(error_of(tmp_path, content))


def test_a_directory_or_missing_file(tmp_path: Path) -> None:
    for path in (tmp_path, tmp_path / "missing.yaml"):
        with pytest.raises(ConfigError, match="cannot read"):
            load_yaml(path)


def test_long_multiline_values_are_folded_and_cut() -> None:
    err = ConfigError("a.b", "got " + repr("x\n" * 10_000))
    assert "\n" not in str(err) and len(str(err)) <= 400 + len("a.b: ")


def test_every_numeric_driver_option_has_a_range() -> None:
    """A driver option that takes a number (its default is one) has a physical range."""
    missing = []
    for kind in ("base", "light"):
        for name in drivers.available(kind):
            cls = drivers.resolve(kind, name)
            injected = set(getattr(cls, "INJECTED", ()))
            for opt, param in driver_options(cls).items():
                numeric = isinstance(param.default, int | float) and not isinstance(
                    param.default, bool
                )
                required = param.default is inspect.Parameter.empty
                if opt not in injected and (numeric or required) and rule_for(name, opt) is None:
                    missing.append(f"{kind}.{name}.{opt}")
    assert not missing, f"add a range to runtime/driver_ranges.py for {missing}"
