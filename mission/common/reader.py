"""Reading YAML files with positions into typed values: every problem a finding at its
line and column, all of them in one pass. Plans, vehicle files and set-up files are all
read through here; each adds the kinds of value its own schema has.
"""

from __future__ import annotations

import contextlib
import difflib
import math
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Protocol, TypeVar

from mission.common.errors import UsageError
from mission.common.findings import Finding, Mark, PlanFileError
from mission.common.yaml_source import Node, NodeMap, NodeScalar, NodeSeq, parse_yaml

__all__ = [
    "Invalid",
    "Keys",
    "Read",
    "Reader",
    "Tries",
    "format_version",
    "kind_of",
    "parse_located",
    "shown_value",
    "unknown_key",
    "usable_file",
]

MAX_COORDINATE_M = 10_000.0  # a building site, not a continent
MAX_ROUTE_ITEMS = 20_000
MAX_POLYGON_POINTS = 10_000

T = TypeVar("T")
Read = Callable[[Node, str], T]


class Invalid(Exception):
    """A value was wrong; the finding is already recorded."""


class _Found(dict[str, tuple[Mark, Node]]):
    """A mapping's keys: a required one that is missing has been reported already, so
    reading it ends that part of the plan (never a KeyError)."""

    def __missing__(self, key: str) -> tuple[Mark, Node]:
        raise Invalid()


class Tries:
    """Reads that may each fail: a failed one has recorded its finding already, gives a
    default so that the rest is still read (every error in one pass), and fails the
    whole at :meth:`check`."""

    def __init__(self) -> None:
        self.failed = False

    def __call__(self, read: Callable[[], T], default: T) -> T:
        try:
            return read()
        except Invalid:
            self.failed = True
            return default

    def each(self, read: Callable[[Node, int], T], nodes: Sequence[Node]) -> list[T]:
        """``read`` of every node, the ones that failed left out."""
        out: list[T] = []
        for i, node in enumerate(nodes):
            try:
                out.append(read(node, i))
            except Invalid:
                self.failed = True
        return out

    def check(self) -> None:
        if self.failed:
            raise Invalid()


class Reader:
    """Reads located nodes against the schema, recording findings."""

    def __init__(self) -> None:
        self.findings: list[Finding] = []

    def error(self, mark: Mark, message: str) -> Invalid:
        self.findings.append(Finding.at(mark, "error", message))
        return Invalid()

    # --- structure ----------------------------------------------------------

    def mapping(
        self, node: Node, what: str, required: tuple[str, ...], optional: tuple[str, ...]
    ) -> dict[str, tuple[Mark, Node]]:
        if not isinstance(node, NodeMap):
            raise self.error(
                node.mark, f"{what} must be a mapping of keys to values, not {kind_of(node)}"
            )
        known = required + optional
        found: dict[str, tuple[Mark, Node]] = _Found()
        suggested: set[str] = set()
        for key, key_mark, value in node.items:
            if key not in known:
                self.error(key_mark, unknown_key(key, what, known))
                suggested.update(difflib.get_close_matches(key, known, n=1, cutoff=0.5))
                continue
            found[key] = (key_mark, value)
        for key in required:
            # A misspelt key has already been reported with its correction.
            if key not in found and key not in suggested:
                self.error(node.mark, f"{what} is missing the required key '{key}'")
        return found

    def sequence(
        self,
        node: Node,
        what: str,
        *,
        min_items: int = 0,
        max_items: int = MAX_ROUTE_ITEMS,
        noun: str = "item",
    ) -> tuple[Node, ...]:
        if not isinstance(node, NodeSeq):
            raise self.error(node.mark, f"{what} must be a list, not {kind_of(node)}")
        if len(node.items) < min_items:
            raise self.error(
                node.mark,
                f"{what} needs at least {min_items} {noun}"
                f"{'s' if min_items != 1 else ''}, has {len(node.items)}",
            )
        if len(node.items) > max_items:
            raise self.error(
                node.mark, f"{what} has {len(node.items)} items; at most {max_items} are allowed"
            )
        return node.items

    # --- scalars ------------------------------------------------------------

    def number(
        self,
        node: Node,
        what: str,
        *,
        low: float | None = None,
        high: float | None = None,
        low_open: bool = False,
        unit: str = "",
    ) -> float:
        value = node.value if isinstance(node, NodeScalar) else None
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or (isinstance(node, NodeScalar) and node.quoted)
        ):
            shown = shown_value(node)
            hint = ""
            if isinstance(node, NodeScalar) and isinstance(node.value, str):
                if node.quoted and isinstance(_plain_number(node.value), float):
                    hint = " (remove the quotes)"
                elif ":" in node.value:
                    hint = " (YAML 1.1 reads this as a base-60 number; write it in decimal)"
            raise self.error(node.mark, f"{what} must be a number{_in(unit)}, not {shown}{hint}")
        number = float(value)
        if not math.isfinite(number):
            raise self.error(node.mark, f"{what} must be a finite number, not {value}")
        if low is not None and (number < low or (low_open and number == low)):
            bound = f"greater than {low:g}" if low_open else f"at least {low:g}"
            raise self.error(node.mark, f"{what} must be {bound}{_unit(unit)}, got {number:g}")
        if high is not None and number > high:
            raise self.error(
                node.mark, f"{what} must be at most {high:g}{_unit(unit)}, got {number:g}"
            )
        return number

    def integer(self, node: Node, what: str) -> int:
        value = node.value if isinstance(node, NodeScalar) else None
        if (
            isinstance(value, bool)
            or not isinstance(value, int)
            or (isinstance(node, NodeScalar) and node.quoted)
        ):
            raise self.error(node.mark, f"{what} must be a whole number, not {shown_value(node)}")
        return value

    def text(
        self, node: Node, what: str, *, allow_numbers: bool = False, max_len: int = 200
    ) -> str:
        value = node.value if isinstance(node, NodeScalar) else None
        if allow_numbers and isinstance(value, int) and not isinstance(value, bool):
            value = str(value)
        if not isinstance(value, str):
            raise self.error(
                node.mark,
                f"{what} must be text, not {shown_value(node)}"
                + (" (put it in quotes)" if isinstance(value, bool) else ""),
            )
        if not value.strip():
            raise self.error(node.mark, f"{what} must not be empty")
        if len(value) > max_len:
            raise self.error(node.mark, f"{what} is {len(value)} characters; at most {max_len}")
        if any(ord(c) < 32 for c in value):
            raise self.error(node.mark, f"{what} contains control characters")
        return value

    def point(self, node: Node, what: str) -> tuple[float, float]:
        items = self.sequence(node, what, max_items=MAX_POLYGON_POINTS)
        if len(items) != 2:
            raise self.error(
                node.mark, f"{what} must be a point [x, y] of two numbers, has {len(items)}"
            )
        lim = MAX_COORDINATE_M
        x = self.number(items[0], f"{what} x", low=-lim, high=lim, unit="m")
        y = self.number(items[1], f"{what} y", low=-lim, high=lim, unit="m")
        return (x, y)

    def points(self, node: Node, what: str, *, min_points: int) -> tuple[tuple[float, float], ...]:
        items = self.sequence(
            node, what, min_items=min_points, max_items=MAX_POLYGON_POINTS, noun="point"
        )
        tries = Tries()
        out = tries.each(lambda item, i: self.point(item, f"point {i + 1} of {what}"), items)
        tries.check()
        return tuple(out)

    def optional(
        self, found: dict[str, tuple[Mark, Node]], key: str, read: Callable[[Node], T], default: T
    ) -> T:
        if key not in found:
            return default
        return read(found[key][1])

    # --- the configuration files' kinds ----------------------------------

    def whole(self, low: int, high: int) -> Read[int]:
        def read(node: Node, what: str) -> int:
            value = self.integer(node, what)
            if not low <= value <= high:
                raise self.error(node.mark, f"{what} must be {low} to {high}, got {value}")
            return value

        return read

    def seconds(self, high: float) -> Read[float]:
        return partial(self._seconds, high=high)

    def _seconds(self, node: Node, what: str, *, high: float) -> float:
        return self.number(node, what, low=0.0, high=high, low_open=True, unit="s")

    def volts(self, node: Node, what: str) -> float:
        return self.number(node, what, low=0.0, high=1.0, low_open=True, unit="V")

    def hex32(self, node: Node, what: str) -> int:
        value = node.value if isinstance(node, NodeScalar) else None
        number = -1
        if isinstance(value, str):
            with contextlib.suppress(ValueError):
                number = int(value, 0)
        elif isinstance(value, int) and not isinstance(value, bool):
            number = value
        if not 0 <= number <= 0xFFFF_FFFF:
            raise self.error(
                node.mark, f"{what} must be a 32-bit number such as 0x000001A2, not {value!r}"
            )
        return number

    def choice(self, options: dict[str, T]) -> Read[T]:
        def read(node: Node, what: str) -> T:
            text = self.text(node, what)
            if text not in options:
                raise self.error(
                    node.mark, f"{what} must be one of {', '.join(options)}, not {text!r}"
                )
            return options[text]

        return read


def kind_of(node: Node) -> str:
    if isinstance(node, NodeMap):
        return "a mapping"
    if isinstance(node, NodeSeq):
        return "a list"
    return shown_value(node)


def shown_value(node: Node) -> str:
    if isinstance(node, NodeMap):
        return "a mapping"
    if isinstance(node, NodeSeq):
        return "a list"
    value = node.value
    if value is None:
        return "nothing (an empty value)"
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, str) or node.quoted:
        shown = str(value) if len(str(value)) <= 40 else str(value)[:37] + "..."
        return f"the text '{shown}'"
    return f"{value!r}"


def _unit(unit: str) -> str:
    return f" {unit}" if unit else ""


_UNIT_WORDS = {"m": "metres", "s": "seconds", "°": "degrees"}


def _in(unit: str) -> str:
    return f" of {_UNIT_WORDS.get(unit, unit)}" if unit else ""


def _plain_number(text: str) -> float | None:
    try:
        number = float(text.strip())
    except ValueError:
        return None
    return number if math.isfinite(number) else None


def unknown_key(key: str, what: str, known: tuple[str, ...]) -> str:
    close = difflib.get_close_matches(key, known, n=1, cutoff=0.5)
    hint = f": did you mean '{close[0]}'?" if close else f"; known keys: {', '.join(known)}"
    return f"unknown key '{key}' in {what}{hint}"


class Keys:
    """One mapping's keys, each read with the mapping's name in its messages. A value
    that is wrong is recorded and gives the default, so that every error of the file
    is found in one pass; :meth:`done` then fails the mapping."""

    def __init__(
        self,
        r: Reader,
        node: Node,
        what: str,
        required: tuple[str, ...],
        optional: tuple[str, ...] = (),
        *,
        prefix: str | None = None,
    ) -> None:
        """``prefix`` starts each key's name in messages (``what`` unless given)."""
        self.r = r
        self.what = what
        self.prefix = what if prefix is None else prefix
        self.node = node
        self.found = r.mapping(node, what, required, optional)
        self.required = required
        self.tries = Tries()

    def __call__(self, key: str, read: Read[T], default: T) -> T:
        if key not in self.found:
            self.tries.failed |= key in self.required  # reported by mapping()
            return default
        name = f"{self.prefix} {key}".lstrip()
        return self.tries(lambda: read(self.found[key][1], name), default)

    def mark(self, key: str) -> Mark:
        """Where ``key``'s value is (the mapping itself when it is absent)."""
        return self.found[key][1].mark if key in self.found else self.node.mark

    def done(self) -> None:
        self.tries.check()


def format_version(r: Reader, key: str, reads: int) -> Read[int]:
    """The reader of a file's format version ``key``: this trackpilot ``reads`` one."""

    def read(node: Node, what: str) -> int:
        version = r.integer(node, what)
        if version != reads:
            raise r.error(
                node.mark,
                f"{key} {version} is not a format this trackpilot reads; it reads {key} {reads}",
            )
        return version

    return read


R = TypeVar("R", bound="Reader")


def parse_located(
    text: str, reader: R, read: Callable[[R, Node], T]
) -> tuple[T | None, list[Finding]]:
    """``read`` of the YAML ``text``'s root, with every finding in file order; None when
    a value was wrong. Plans, vehicle files and set-up files go through here."""
    root, findings = parse_yaml(text)
    if root is None:
        return None, findings
    reader.findings = findings
    try:
        value = read(reader, root)
    except Invalid:
        return None, _sorted(reader.findings)
    return value, _sorted(reader.findings)


def _sorted(findings: list[Finding]) -> list[Finding]:
    return sorted(findings, key=lambda f: (f.line, f.column))


class LoadedFile(Protocol):
    """A configuration file as read: every finding, and whether it can be used."""

    findings: list[Finding]

    @property
    def usable(self) -> bool: ...


L = TypeVar("L", bound=LoadedFile)


def usable_file(path: Path, load: Callable[[Path], L], what: str, say: Callable[[str], None]) -> L:
    """``load(path)``, its warnings said; UsageError with every error at its line when it
    cannot be used (``what`` names the kind of file in the message)."""
    try:
        loaded = load(path)
    except PlanFileError as exc:
        raise UsageError(str(exc)) from None
    lines = tuple(finding.format(str(path)) for finding in loaded.findings)
    if not loaded.usable:
        raise UsageError(f"{path} is not a usable {what}: fix the errors above", details=lines)
    for line in lines:
        say(line)
    return loaded
