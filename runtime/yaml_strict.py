"""Strict YAML for config files: size cap, UTF-8 text only, bounded nesting and aliases, no
duplicate keys.

Every failure is a ``ConfigError`` on one line, ``<file>: line L, column C: <problem>`` for a
syntax error or ``<key path>: duplicate key (line L; first at line K)`` for a repeated key.
"""

from __future__ import annotations

import math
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
#: aliases (``*name``, ``<<: *name``) in one file: a config reuses a section a few times; a
#: "billion laughs" document needs many, each doubling what a reader of the result walks
MAX_ALIASES = 64
#: nodes of the document with every alias expanded (what ``json.dumps`` or a deep copy of the
#: loaded value visits); the shipped configs have a few hundred
MAX_EXPANDED_NODES = 20_000


class _Loader(yaml.SafeLoader):
    """SafeLoader whose composer refuses nesting deeper than MAX_DEPTH and more than
    MAX_ALIASES aliases."""

    depth = 0
    aliases = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        self.depth += 1
        try:
            event = self.peek_event()  # type: ignore[no-untyped-call]
            if self.depth > MAX_DEPTH:
                raise _too_much(f"nested deeper than {MAX_DEPTH} levels", event)
            if isinstance(event, yaml.AliasEvent):
                self.aliases += 1
                if self.aliases > MAX_ALIASES:
                    raise _too_much(f"more than {MAX_ALIASES} aliases", event)
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1


def _too_much(problem: str, event: Any) -> yaml.composer.ComposerError:
    return yaml.composer.ComposerError(None, None, problem, event.start_mark)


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


def expanded_size(root: Any) -> float:
    """Nodes of the tree with every alias expanded (inf when an alias sits inside its own
    anchor), each shared node sized once; depth-first without recursion."""
    sizes: dict[int, float] = {}
    open_: set[int] = set()  # entered, children not all sized: met again below itself = cycle
    stack: list[tuple[Any, bool]] = [(root, False)]
    while stack:
        node, children_done = stack.pop()
        if children_done:
            sizes[id(node)] = 1 + sum(sizes[id(k)] for k in _children(node))
            open_.discard(id(node))
        elif id(node) in open_:
            return math.inf
        elif id(node) not in sizes:
            open_.add(id(node))
            stack.append((node, True))
            stack.extend((k, False) for k in _children(node))
    return sizes[id(root)]


def _children(node: Any) -> list[Any]:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    return []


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


def check_expansion(root: Any, source: str) -> None:
    """Aliases must not expand the document past MAX_EXPANDED_NODES, nor contain themselves."""
    size = expanded_size(root)
    if size == math.inf:
        raise ConfigError(source, "an alias inside its own anchor (the value would be endless)")
    if size > MAX_EXPANDED_NODES:
        raise ConfigError(source, f"aliases expand to more than {MAX_EXPANDED_NODES} YAML nodes")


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
        if loader.aliases:
            check_expansion(node, source)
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
