"""YAML to a tree of located nodes: every value knows its line and column.

PyYAML's composer gives every node a start mark; we build the plan from those
nodes, never from ``safe_load``'s plain data, so that every finding can name its
place. Three of PyYAML's habits are refused or undone here:

- aliases and anchors are refused while parsing, before anything is expanded (a
  plan has no use for them, and a few hundred bytes of them can expand to
  millions of nodes);
- duplicate keys are reported (PyYAML silently keeps the last);
- plain scalars are resolved by YAML 1.2's core schema, not 1.1's: ``no`` is the
  string "no", ``12:30`` a string, ``017`` the integer 17 and ``1e3`` a number.
"""

from __future__ import annotations

import math
import re
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import yaml

from mission.common.findings import Finding, Mark, PlanFileError

__all__ = ["MAX_PLAN_BYTES", "Node", "NodeMap", "NodeScalar", "NodeSeq", "parse_yaml", "read_text"]

MAX_PLAN_BYTES = 1_000_000  # a plan of thousands of route items is well under 1 MB
MAX_DEPTH = 32  # a plan nests five levels (route, item, point list, point, value)
MAX_NUMBER_DIGITS = 100  # no plan value has more digits


@dataclass(frozen=True, slots=True)
class NodeScalar:
    value: object  # None, bool, int, float or str
    mark: Mark
    quoted: bool


@dataclass(frozen=True, slots=True)
class NodeSeq:
    items: tuple[Node, ...]
    mark: Mark


@dataclass(frozen=True, slots=True)
class NodeMap:
    items: tuple[tuple[str, Mark, Node], ...]  # key, the key's mark, value
    mark: Mark


Node = NodeScalar | NodeSeq | NodeMap


class _Position(Protocol):
    """A YAML mark, from the Python parser or libyaml's."""

    line: int
    column: int


class _AliasRefused(Exception):
    def __init__(self, mark: _Position | None, what: str) -> None:
        super().__init__(what)
        self.mark = mark


def _compose(text: str) -> yaml.Node | None:
    """The node tree of ``text``, refusing aliases and anchors before composing.

    With libyaml (PyYAML's C extension, in its wheels) the events are scanned in C for
    aliases and anchors, then the text is composed in C; without it, a Python composer
    refuses them as it meets them.
    """
    if getattr(yaml, "__with_libyaml__", False):
        depth = 0
        for event in yaml.parse(text, Loader=yaml.CSafeLoader):
            if isinstance(event, yaml.CollectionStartEvent):
                depth += 1
                if depth > MAX_DEPTH:
                    raise _TooDeep(event.start_mark)
            elif isinstance(event, yaml.CollectionEndEvent):
                depth -= 1
            if isinstance(event, yaml.AliasEvent):
                raise _AliasRefused(event.start_mark, f"YAML alias '*{event.anchor}'")
            anchor = getattr(event, "anchor", None)
            if anchor is not None:
                raise _AliasRefused(event.start_mark, f"YAML anchor '&{anchor}'")
        return yaml.compose(text, Loader=yaml.CSafeLoader)
    loader = _Loader(text)
    try:
        return loader.get_single_node()
    finally:
        loader.dispose()


class _TooDeep(Exception):
    def __init__(self, mark: _Position | None) -> None:
        super().__init__("nested too deep")
        self.mark = mark


class _Loader(yaml.SafeLoader):
    """A composer that refuses aliases and anchors as soon as the parser sees them,
    and nesting deeper than any plan has."""

    depth = 0

    def compose_node(self, parent, index):  # type: ignore[no-untyped-def]
        if self.check_event(yaml.CollectionStartEvent) and self.depth >= MAX_DEPTH:
            raise _TooDeep(self.peek_event().start_mark)  # type: ignore[no-untyped-call]
        self.depth += 1
        try:
            return self._compose_node(parent, index)  # type: ignore[no-untyped-call]
        finally:
            self.depth -= 1

    def _compose_node(self, parent, index):  # type: ignore[no-untyped-def]
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()  # type: ignore[no-untyped-call]
            raise _AliasRefused(event.start_mark, f"YAML alias '*{event.anchor}'")
        event = self.peek_event()  # type: ignore[no-untyped-call]
        anchor = getattr(event, "anchor", None)
        if anchor is not None:
            raise _AliasRefused(event.start_mark, f"YAML anchor '&{anchor}'")
        return super().compose_node(parent, index)


_NULL = re.compile(r"^(?:~|null|Null|NULL|)$")
_BOOL = re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$")
_INT = re.compile(r"^[-+]?[0-9]+$")
_FLOAT = re.compile(r"^[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?$")
_SPECIAL = re.compile(r"^(?:[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$")


class _TooLong(ValueError):
    """A number with more digits than any plan value."""


def _resolve_plain(text: str) -> object:
    """YAML 1.2 core schema for plain (unquoted) scalars."""
    if _NULL.match(text):
        return None
    if _BOOL.match(text):
        return text.lower() == "true"
    if (_INT.match(text) or _FLOAT.match(text)) and len(text) > MAX_NUMBER_DIGITS:
        raise _TooLong(text)
    if _INT.match(text):
        return int(text)
    if _FLOAT.match(text):
        return float(text)
    if _SPECIAL.match(text):
        return float(text.lower().replace(".", "", 1)) if "nan" not in text.lower() else math.nan
    return text


def _mark(node: yaml.Node, path: str) -> Mark:
    return Mark(node.start_mark.line + 1, node.start_mark.column + 1, path)


def _key_text(value: object) -> str:
    return value if isinstance(value, str) else str(value)


# The tags PyYAML's resolver gives untagged nodes; any other tag was written by hand
# (``!!python/object``, ``!!set``, ``!custom``) and has no meaning in a plan.
_STANDARD_TAGS = frozenset(
    f"tag:yaml.org,2002:{t}"
    for t in ("str", "int", "float", "bool", "null", "timestamp", "seq", "map")
)


def _convert(node: yaml.Node, path: str, findings: list[Finding]) -> Node:
    mark = _mark(node, path)
    if node.tag not in _STANDARD_TAGS:
        findings.append(
            Finding.at(mark, "error", f"YAML tag '{node.tag}' has no meaning in a plan: remove it")
        )
    if isinstance(node, yaml.ScalarNode):
        quoted = node.style in ("'", '"', "|", ">")
        try:
            value: object = node.value if quoted else _resolve_plain(node.value)
        except _TooLong:
            findings.append(
                Finding.at(
                    mark,
                    "error",
                    f"a number of {len(node.value)} characters: no plan value has more than "
                    f"{MAX_NUMBER_DIGITS}",
                )
            )
            value = None
        return NodeScalar(value, mark, quoted)
    if isinstance(node, yaml.SequenceNode):
        return NodeSeq(
            tuple(_convert(child, f"{path}[{i}]", findings) for i, child in enumerate(node.value)),
            mark,
        )
    assert isinstance(node, yaml.MappingNode)
    items: list[tuple[str, Mark, Node]] = []
    seen: dict[str, Mark] = {}
    for key_node, value_node in node.value:
        if not isinstance(key_node, yaml.ScalarNode):
            findings.append(
                Finding.at(
                    _mark(key_node, path),
                    "error",
                    "a key must be a plain name, not a list or a mapping",
                )
            )
            continue
        try:
            key = _key_text(
                _resolve_plain(key_node.value) if key_node.style is None else key_node.value
            )
        except _TooLong:
            key = key_node.value[:20] + "..."
        child_path = f"{path}.{key}" if path else key
        key_mark = _mark(key_node, child_path)
        if key in seen:
            first = seen[key]
            findings.append(
                Finding.at(
                    key_mark,
                    "error",
                    f"duplicate key '{key}' (first at line {first.line}): remove one of them",
                )
            )
            continue
        seen[key] = key_mark
        items.append((key, key_mark, _convert(value_node, child_path, findings)))
    return NodeMap(tuple(items), mark)


def _kind_of(mode: int) -> str:
    if stat.S_ISFIFO(mode):
        return "a named pipe (FIFO)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def read_text(path: Path, *, what: str = "plan", empty_hint: str | None = None) -> str:
    """The ``what`` file's text (a plan by default), or :class:`PlanFileError` with a
    one-line reason."""
    if not path.exists():
        raise PlanFileError(f"{path}: no such file")
    if path.is_dir():
        raise PlanFileError(f"{path}: is a directory, not a {what} file")
    try:
        info = path.stat()
        if not stat.S_ISREG(info.st_mode):
            # Reading a pipe waits for a writer; a device may never end.
            raise PlanFileError(f"{path}: is {_kind_of(info.st_mode)}, not a {what} file")
        size = info.st_size
        if size > MAX_PLAN_BYTES:
            raise PlanFileError(
                f"{path}: {size} bytes is more than a {what} file may be ({MAX_PLAN_BYTES} bytes)"
            )
        data = path.read_bytes()
    except OSError as exc:
        raise PlanFileError(f"{path}: cannot be read: {exc.strerror or exc}") from None
    if len(data) > MAX_PLAN_BYTES:
        raise PlanFileError(f"{path}: more than {MAX_PLAN_BYTES} bytes")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise PlanFileError(
            f"{path}:{line}: not UTF-8 text (byte 0x{data[exc.start]:02x}); save the {what} "
            "file as UTF-8"
        ) from None
    if not text.strip():
        raise PlanFileError(
            f"{path}: is empty; "
            + (empty_hint or "a plan needs at least 'plan', 'name', 'site', 'start' and 'route'")
        )
    return text


def _refused_at(mark: _Position | None, message: str) -> Finding:
    line, column = (mark.line + 1, mark.column + 1) if mark else (1, 1)
    return Finding("error", line, column, "", message)


def parse_yaml(text: str) -> tuple[Node | None, list[Finding]]:
    """Compose ``text`` into located nodes; YAML errors become findings."""
    findings: list[Finding] = []
    if len(text.encode("utf-8", "surrogatepass")) > MAX_PLAN_BYTES:
        return None, [Finding("error", 1, 1, "", f"more than {MAX_PLAN_BYTES} bytes")]
    if "\x00" in text:
        line = text[: text.index("\x00")].count("\n") + 1
        return None, [Finding("error", line, 1, "", "NUL character: this is not a text file")]
    try:
        root = _compose(text)
    except _TooDeep as exc:
        deep = f"lists and mappings nested more than {MAX_DEPTH} deep: a plan needs a few levels"
        return None, [_refused_at(exc.mark, deep)]
    except _AliasRefused as exc:
        alias = f"{exc} refused: a plan may not use anchors or aliases; write each value out"
        return None, [_refused_at(exc.mark, alias)]
    except yaml.reader.ReaderError as exc:
        before = text[: exc.position]
        line = before.count("\n") + 1
        column = exc.position - (before.rfind("\n") + 1) + 1
        return None, [
            Finding(
                "error",
                line,
                column,
                "",
                f"character U+{exc.character:04X} is not allowed in YAML: remove it",
            )
        ]
    except yaml.MarkedYAMLError as exc:
        m = exc.problem_mark or exc.context_mark
        line, column = (m.line + 1, m.column + 1) if m is not None else (1, 1)
        problem = exc.problem or exc.context or "invalid YAML"
        return None, [Finding("error", line, column, "", f"YAML syntax error: {problem}")]
    except yaml.YAMLError as exc:
        return None, [Finding("error", 1, 1, "", f"YAML error: {exc}")]
    if root is None:
        return None, [Finding("error", 1, 1, "", "the file holds no YAML document")]
    return _convert(root, "", findings), findings
