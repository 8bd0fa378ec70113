"""The layout the architecture promises (docs/architecture.md), held by reading the code."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
PACKAGES = ("mission", "vehicle")
MAX_BODY_LINES = 80  # a function's body, docstring included (its signature not)
MAX_CLASS_LINES = 400


def _modules(*roots: str) -> list[Path]:
    return sorted(p for root in roots for p in (ROOT / root).rglob("*.py"))


def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _too_long(path: Path) -> list[str]:
    where = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            lines = (node.end_lineno or node.lineno) - node.body[0].lineno + 1
            if lines > MAX_BODY_LINES:
                found.append(f"{where}:{node.lineno} {node.name}: {lines} lines")
        elif isinstance(node, ast.ClassDef):
            lines = (node.end_lineno or node.lineno) - node.lineno + 1
            if lines > MAX_CLASS_LINES:
                found.append(f"{where}:{node.lineno} {node.name}: {lines} lines")
    return found


def test_no_long_functions_or_classes():
    found = [line for path in _modules(*PACKAGES) for line in _too_long(path)]
    assert not found, "\n".join(found)


@pytest.mark.parametrize("path", _modules("vehicle"), ids=lambda p: str(p.relative_to(ROOT)))
def test_vehicle_imports_nothing_of_the_operator_side(path):
    forbidden = ("mission", "typer", "yaml", "rerun")
    bad = {n for n in _imports(path) if n.split(".")[0] in forbidden}
    assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_only_the_command_line_imports_its_modules():
    # Driving the whole command (``from mission.cli import app``) is what tests and
    # benchmarks of the command line do; its modules hold nothing anyone else needs.
    outside = [
        p for p in _modules("mission", "vehicle", "benchmarks", "tests") if "cli" not in p.parts
    ]
    bad = [
        str(p.relative_to(ROOT))
        for p in outside
        if any(n.startswith("mission.cli.") for n in _imports(p))
    ]
    assert not bad, bad


def test_the_checker_can_fail(tmp_path):
    # A function of 81 body lines is found, one of 80 is not: the check is not vacuous.
    for lines, found in ((MAX_BODY_LINES + 1, True), (MAX_BODY_LINES, False)):
        body = "\n".join(f"    x{i} = {i}" for i in range(lines))
        path = tmp_path / f"probe{lines}.py"
        path.write_text(f"def f():\n{body}\n", encoding="utf-8")
        assert bool(_too_long(path)) is found
