"""The README's Quick start holds exactly two one-line commands, and CI runs the second."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]


def quick_start_commands() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = re.search(r"^## Quick start\n(.*?)(?=^## )", text, re.S | re.M)
    assert section, "README has no Quick start section"
    blocks = re.findall(r"```sh\n(.*?)```", section.group(1), re.S)
    assert len(blocks) == 1, "Quick start must have exactly one sh block"
    return [line for line in blocks[0].splitlines() if line.strip()]


def test_two_commands():
    commands = quick_start_commands()
    assert len(commands) == 2
    assert "trackpilot" in commands[0]
    assert "pytest" in commands[1]


def test_the_readme_example_plan_is_valid():
    from mission.plan import check_plan, parse_plan

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"## Site plans\n.*?```yaml\n(.*?)```", text, re.S)
    assert block, "README has no example plan"
    loaded = parse_plan(block.group(1))
    assert loaded.plan is not None, loaded.findings
    assert check_plan(loaded.plan).valid


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    run_lines = [ln for ln in ci.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    assert quick_start_commands()[1] in run_lines
