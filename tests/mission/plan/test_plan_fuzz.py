"""Bad input of every kind: mutated example plans give a plan or located findings, nothing else."""

import time
import tracemalloc
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from mission.cli import app
from mission.common.yaml_source import MAX_PLAN_BYTES
from mission.plan import PlanFileError, check_plan, load_plan, parse_plan

ROOT = Path(__file__).parents[3]
PLANS = sorted((ROOT / "plans").glob("*.yaml")) + sorted(
    (ROOT / "plans" / "checked").glob("*.yaml")
)
TEXTS = [p.read_text(encoding="utf-8") for p in PLANS]


def outcome_is_clean(text: str) -> None:
    """Either a valid plan, or findings that all carry a line and a column in the file."""
    result = parse_plan(text)
    lines = text.count("\n") + 2
    findings = result.findings
    if result.plan is not None:
        findings = check_plan(result.plan).findings
    else:
        assert any(f.severity == "error" for f in findings)
    for f in findings:
        assert 1 <= f.line <= lines and f.column >= 1
        assert f.message


TOKENS = [
    "",
    "-",
    ":",
    "[",
    "]",
    "{",
    "}",
    "&a",
    "*a",
    "!!python/name:os.system",
    "~",
    "null",
    "no",
    "yes",
    "1e3",
    "0x10",
    "12:30",
    ".inf",
    "-.nan",
    "'",
    '"',
    "?",
    "|",
    ">",
    "#",
    "\t",
    "line",
    "turn",
    "station",
    "left",
    "right",
    "id",
    "at",
    "[1, 2]",
    "[[0, 0]]",
    "-1e308",
    "1e999",
    "0",
    "-0.0",
    "99999999999999999999",
    "é",
    "\u2028",
    "{x: 1}",
    "1" * 5000,
    "[" * 40 + "]" * 40,
    "- " * 50,
]


@settings(max_examples=150)
@given(st.sampled_from(TEXTS), st.data())
def test_token_mutations(text, data):
    # Replace a random stretch of the plan with a YAML-ish token.
    i = data.draw(st.integers(0, len(text)))
    j = data.draw(st.integers(i, min(len(text), i + 12)))
    outcome_is_clean(text[:i] + data.draw(st.sampled_from(TOKENS)) + text[j:])


@settings(max_examples=100)
@given(st.sampled_from(TEXTS), st.data())
def test_line_mutations(text, data):
    # Delete, duplicate, swap or re-indent whole lines: structure changes.
    lines = text.splitlines()
    k = data.draw(st.integers(0, len(lines) - 1))
    op = data.draw(st.sampled_from(["delete", "duplicate", "swap", "indent", "dedent"]))
    if op == "delete":
        del lines[k]
    elif op == "duplicate":
        lines.insert(k, lines[k])
    elif op == "swap" and k + 1 < len(lines):
        lines[k], lines[k + 1] = lines[k + 1], lines[k]
    elif op == "indent":
        lines[k] = "  " + lines[k]
    else:
        lines[k] = lines[k].lstrip()
    outcome_is_clean("\n".join(lines) + "\n")


@settings(max_examples=100)
@given(st.sampled_from(TEXTS), st.data())
def test_value_mutations(text, data):
    # Replace a number with another number: geometry, ranges and cross-checks change.
    import re

    numbers = list(re.finditer(r"-?\d+(\.\d+)?", text))
    m = data.draw(st.sampled_from(numbers))
    value = data.draw(st.one_of(st.integers(-1000, 1000), st.floats(-100, 100, allow_nan=False)))
    outcome_is_clean(text[: m.start()] + repr(value) + text[m.end() :])


@settings(max_examples=100)
@given(st.sampled_from(TEXTS), st.data())
def test_byte_mutations(tmp_path_factory, text, data):
    raw = bytearray(text.encode("utf-8"))
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    path = tmp_path_factory.mktemp("fuzz") / "plan.yaml"
    path.write_bytes(bytes(raw))
    try:
        loaded = load_plan(path)
    except PlanFileError as exc:
        assert "\n" not in str(exc) and str(path) in str(exc)
        return
    if loaded.plan is not None:
        check_plan(loaded.plan)
    for f in loaded.findings:
        assert f.line >= 1 and f.column >= 1


def billion_laughs(levels: int = 9) -> str:
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for k in range(1, levels):
        refs = ", ".join([f"*a{k - 1}"] * 9)
        lines.append(f"a{k}: &a{k} [{refs}]")
    return "\n".join(lines) + "\n"


@settings(max_examples=150)
@given(st.sampled_from(TEXTS), st.data())
def test_key_deletions(text, data):
    # Drop one `key: value` from a flow mapping (a landmark without its id, a station
    # without its at): every required key that goes missing is a finding, not a crash.
    import re

    value = r"(?:\[\[.*?\]\]|\[[^\]]*\]|[^,{}\[\]]+)"
    pairs = [(m, "{") for m in re.finditer(r"\{[a-z_]+: " + value + ", ", text)]
    pairs += [(m, "") for m in re.finditer(r", [a-z_]+: " + value + r"(?=[,}])", text)]
    m, keep = data.draw(st.sampled_from(pairs))
    outcome_is_clean(text[: m.start()] + keep + text[m.end() :])


def test_the_python_composer_refuses_depth_and_aliases_as_libyaml_does(monkeypatch):
    import yaml

    deep = "plan: 1\nroute: " + "[" * 100 + "]" * 100 + "\n"
    alias = "a: &x 1\nb: *x\n"
    with_c = [parse_plan(t).findings[0].message for t in (deep, alias)]
    monkeypatch.setattr(yaml, "__with_libyaml__", False)
    without = [parse_plan(t).findings[0].message for t in (deep, alias)]
    assert "nested more than 32 deep" in with_c[0] and without[0] == with_c[0]
    assert "anchor" in with_c[1] and "anchor" in without[1]


def test_alias_bomb_is_refused_small_and_fast():
    text = billion_laughs()
    tracemalloc.start()
    start = time.perf_counter()
    result = parse_plan(text)
    elapsed = time.perf_counter() - start
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert result.plan is None
    assert "anchor" in result.findings[0].message and result.findings[0].line == 1
    assert peak < 50 * 1024 * 1024
    # Not a timing test: expanding 9^9 nodes would take minutes, refusing takes ms.
    assert elapsed < 5.0


runner = CliRunner()


@pytest.mark.parametrize(
    "content,message",
    [
        (b"\xff\xfe plan: 1\n", "not UTF-8"),
        (b"", "is empty"),
        (b"   \n\n", "is empty"),
        (b"x" * (MAX_PLAN_BYTES + 1), "bytes"),
    ],
)
def test_unreadable_files_get_one_line(tmp_path, content, message):
    path = tmp_path / "plan.yaml"
    path.write_bytes(content)
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2
    assert message in result.output
    assert len(result.output.strip().splitlines()) == 1


def test_pipes_and_devices_are_refused_by_kind(tmp_path):
    import os

    fifo = tmp_path / "plan.fifo"
    os.mkfifo(fifo)  # no writer: reading it would wait forever
    for target, message in (
        (fifo, "is a named pipe (FIFO)"),
        (Path("/dev/zero"), "is a character device"),
    ):
        result = runner.invoke(app, ["validate", str(target)])
        assert result.exit_code == 2 and message in result.output, result.output
        assert len(result.output.strip().splitlines()) == 1


def test_missing_and_directory(tmp_path):
    for target, message in ((tmp_path / "nope.yaml", "no such file"), (tmp_path, "is a directory")):
        result = runner.invoke(app, ["validate", str(target)])
        assert result.exit_code == 2
        assert message in result.output and len(result.output.strip().splitlines()) == 1


def test_usage_error_exits_2():
    assert runner.invoke(app, ["validate"]).exit_code == 2
