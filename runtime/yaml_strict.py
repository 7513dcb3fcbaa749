"""Strict YAML for config files: size cap, UTF-8 text only, bounded nesting, no duplicate keys.

Every failure is a ``ConfigError`` on one line, ``<file>: line L, column C: <problem>`` for a
syntax error or ``<key path>: duplicate key (line L; first at line K)`` for a repeated key.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from adacov.runtime.config_errors import ConfigError, join

#: a config is a few KiB; anything this large is the wrong file (a log, a disk image, /dev/zero)
MAX_CONFIG_BYTES = 1 << 20
#: YAML nesting deeper than this is not a config (and recursion in PyYAML's composer would blow
#: Python's stack near ~1000 levels); the shipped configs nest 5 deep
MAX_DEPTH = 32
MERGE_TAG = "tag:yaml.org,2002:merge"


class _Loader(yaml.SafeLoader):
    """SafeLoader whose composer refuses nesting deeper than MAX_DEPTH."""

    depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        self.depth += 1
        try:
            if self.depth > MAX_DEPTH:
                mark = self.peek_event().start_mark  # type: ignore[no-untyped-call]
                raise yaml.composer.ComposerError(
                    None, None, f"nested deeper than {MAX_DEPTH} levels", mark
                )
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1


def read_text(path: Path) -> str:
    """The file as text: at most MAX_CONFIG_BYTES, no NUL byte, valid UTF-8."""
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError(str(path), f"cannot read: {exc.strerror or exc}") from exc
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(str(path), f"larger than {MAX_CONFIG_BYTES} bytes: not a config file")
    nul = raw.find(b"\0")
    if nul >= 0:
        raise ConfigError(str(path), f"binary file (NUL byte at offset {nul})")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(
            str(path), f"not UTF-8 text (byte 0x{raw[exc.start]:02x} on line {line})"
        ) from exc


def _where(mark: Any) -> str:
    return f"line {mark.line + 1}, column {mark.column + 1}"


def yaml_message(exc: yaml.YAMLError) -> str:
    """A PyYAML error on one line: where, what, and the context it was in."""
    if not isinstance(exc, yaml.MarkedYAMLError):
        return str(exc)
    parts = [exc.problem or "invalid YAML"]
    if exc.context:
        ctx = exc.context
        if exc.context_mark is not None and exc.context_mark != exc.problem_mark:
            ctx += f" at {_where(exc.context_mark)}"
        parts.append(f"({ctx})")
    text = " ".join(parts)
    return f"{_where(exc.problem_mark)}: {text}" if exc.problem_mark is not None else text


def _scalar_key(node: Any, path: str) -> str:
    if not isinstance(node, yaml.ScalarNode) or node.tag != "tag:yaml.org,2002:str":
        shown = str(node.value) if isinstance(node, yaml.ScalarNode) else f"<{node.id}>"
        raise ConfigError(
            join(path, shown), f"keys must be strings ({_where(node.start_mark)}; quote it)"
        )
    return str(node.value)


def check_nodes(root: Any) -> None:
    """Walk the composed tree once (aliases are not walked twice): duplicate and non-string keys
    are errors named by their key path."""
    stack: list[tuple[Any, str]] = [(root, "")]
    seen: set[int] = set()
    while stack:
        node, path = stack.pop()
        if id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, yaml.SequenceNode):
            stack.extend((item, join(path, i)) for i, item in enumerate(node.value))
        elif isinstance(node, yaml.MappingNode):
            first: dict[str, Any] = {}
            for key_node, value_node in node.value:
                if key_node.tag == MERGE_TAG:
                    stack.append((value_node, path))
                    continue
                key = _scalar_key(key_node, path)
                where = join(path, key)
                if key in first:
                    raise ConfigError(
                        where,
                        f"duplicate key ({_where(key_node.start_mark)}; first at line "
                        f"{first[key].line + 1})",
                    )
                first[key] = key_node.start_mark
                stack.append((value_node, where))


def parse_yaml(text: str, source: str) -> Any:
    """Compose, check and construct one YAML document; errors are one-line ConfigErrors."""
    try:
        loader = _Loader(text)  # the reader refuses control characters here
    except yaml.reader.ReaderError as exc:
        line = text.count("\n", 0, exc.position) + 1
        what = f"character #x{exc.character:04x} on line {line}: {exc.reason}"
        raise ConfigError(source, f"invalid YAML: {what}") from exc
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        check_nodes(node)
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        raise ConfigError(source, f"invalid YAML: {yaml_message(exc)}") from exc
    except ConfigError:  # a key error of check_nodes, already named by its key path
        raise
    except (ValueError, OverflowError) as exc:  # e.g. int() of a 5000-digit integer
        raise ConfigError(source, f"invalid YAML value: {exc}") from exc
    finally:
        loader.dispose()


def load_yaml_file(path: str | Path) -> Any:
    """Read and parse a config file (any YAML value; the caller checks its shape)."""
    p = Path(path)
    return parse_yaml(read_text(p), str(p))
