"""Every invalid test plan is refused at its line with a message that says what to change."""

from pathlib import Path

import pytest
from typer.testing import CliRunner

from mission.cli import app
from mission.plan import check_plan, load_plan

INVALID = sorted((Path(__file__).parents[2] / "plans" / "invalid").glob("*.yaml"))


def expectation(path: Path) -> tuple[int, str]:
    first = path.read_text(encoding="utf-8").splitlines()[0]
    assert first.startswith("# expect: "), f"{path.name} has no '# expect: LINE message' header"
    line, message = first.removeprefix("# expect: ").split(" ", 1)
    return int(line), message


def findings_of(path: Path):
    loaded = load_plan(path)
    if loaded.plan is None:
        return loaded.findings
    return check_plan(loaded.plan).findings


def test_there_is_a_corpus():
    assert len(INVALID) >= 30


@pytest.mark.parametrize("path", INVALID, ids=lambda p: p.stem)
def test_refused_at_its_line(path):
    line, message = expectation(path)
    errors = [f for f in findings_of(path) if f.severity == "error"]
    assert errors, f"{path.name} was accepted"
    at_line = [f for f in errors if f.line == line]
    assert any(message in f.message for f in at_line), (
        f"{path.name}: wanted '{message}' at line {line}, got "
        + "; ".join(f"{f.line}:{f.column} {f.message}" for f in errors)
    )
    assert all(f.line >= 1 and f.column >= 1 for f in errors)


@pytest.mark.parametrize("path", INVALID[:5], ids=lambda p: p.stem)
def test_validate_exits_1_with_compiler_style_lines(path):
    line, _ = expectation(path)
    result = CliRunner().invoke(app, ["validate", str(path)])
    assert result.exit_code == 1
    assert f"{path}:{line}:" in result.stdout
    assert ": error: " in result.stdout
    assert "Traceback" not in result.output
