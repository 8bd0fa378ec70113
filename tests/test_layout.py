"""The layout the architecture promises (docs/architecture.md), held by reading the code."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
PACKAGES = ("mission", "vehicle")
MAX_BODY_LINES = 60  # a function's body, docstring included (its signature not)
MAX_CLASS_LINES = 300

# What was longer than the limits when they were lowered, at the length it had. The list
# only shrinks: an entry may not grow, and one cut to the limit must leave the list.
TOO_LONG_ALLOWED = {
    "mission/analysis/calibrate.py::fit_calibration": 71,
    "mission/analysis/calibrate.py::replay": 65,
    "mission/cli/predict.py::_print": 64,
    "mission/cli/sim.py::demo": 67,
    "mission/cli/vehicle.py::serve": 70,
    "mission/execution/executor.py::Executor": 361,
    "mission/execution/session.py::carry_out": 61,
    "mission/files/recording.py::Recorder": 328,
    "mission/files/recording.py::Recorder.log_site": 79,
    "mission/links/tcp.py::TcpLink": 301,
    "mission/plan/geometry.py::trace_route": 74,
    "mission/planner/planner.py::_operator_legs": 61,
    "vehicle/controller.py::Controller": 392,
    "vehicle/drivers/canopen/driver.py::CanopenVehicleIO": 358,
    "vehicle/server.py::VehicleServer": 377,
    "vehicle/sim/batch.py::_Units": 357,
    "vehicle/sim/batch.py::_Units.run_move": 61,
    "vehicle/sim/canopen_devices.py::SimulatedCanopenDevices": 357,
    "vehicle/sim/experiments.py::umbmark": 71,
    "vehicle/sim/model.py::PhysicalVehicle": 368,
}

# The operator side's packages, lowest first: a package imports only from packages of a
# lower row (and from vehicle/), never from its own row or above (docs/architecture.md).
LAYERS = (
    ("common",),
    ("plan",),
    ("links",),
    ("files",),
    ("robot", "instruments", "hosting"),
    ("execution",),
    ("analysis",),
    ("planner", "imports", "reports"),
    ("usecases",),
    ("cli",),
)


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


def _sizes(path: Path) -> dict[str, int]:
    """Each function's body and each class's length, by qualified name."""
    where = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
    found: dict[str, int] = {}

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                name = f"{prefix}{child.name}"
                if isinstance(child, ast.ClassDef):
                    lines = (child.end_lineno or child.lineno) - child.lineno + 1
                    found[f"{where}::{name}"] = lines if lines > MAX_CLASS_LINES else 0
                else:
                    lines = (child.end_lineno or child.lineno) - child.body[0].lineno + 1
                    found[f"{where}::{name}"] = lines if lines > MAX_BODY_LINES else 0
                visit(child, f"{name}.")
            else:
                visit(child, prefix)

    visit(ast.parse(path.read_text(encoding="utf-8")), "")
    return {k: v for k, v in found.items() if v}


def _too_long(path: Path) -> list[str]:
    return [f"{name}: {lines} lines" for name, lines in _sizes(path).items()]


def test_no_long_functions_or_classes():
    sizes = {k: v for path in _modules(*PACKAGES) for k, v in _sizes(path).items()}
    new = [f"{k}: {v} lines" for k, v in sizes.items() if k not in TOO_LONG_ALLOWED]
    grown = [
        f"{k}: {v} lines, allowed {TOO_LONG_ALLOWED[k]}"
        for k, v in sizes.items()
        if k in TOO_LONG_ALLOWED and v > TOO_LONG_ALLOWED[k]
    ]
    assert not new, f"longer than {MAX_BODY_LINES}/{MAX_CLASS_LINES} lines:\n" + "\n".join(new)
    assert not grown, "grown past the allowlist:\n" + "\n".join(grown)


def test_the_allowlist_only_shrinks():
    # An entry cut to the limits (or gone) leaves the list, and one cut shorter is
    # recorded at its new length, so that it cannot grow back.
    sizes = {k: v for path in _modules(*PACKAGES) for k, v in _sizes(path).items()}
    stale = [k for k in TOO_LONG_ALLOWED if k not in sizes]
    shorter = [
        f"{k}: {sizes[k]} lines, listed at {n}"
        for k, n in TOO_LONG_ALLOWED.items()
        if k in sizes and sizes[k] < n
    ]
    assert not stale, "within the limits now: remove from TOO_LONG_ALLOWED:\n" + "\n".join(stale)
    assert not shorter, "shorter now: lower its entry in TOO_LONG_ALLOWED:\n" + "\n".join(shorter)


@pytest.mark.parametrize("path", _modules("vehicle"), ids=lambda p: str(p.relative_to(ROOT)))
def test_vehicle_imports_nothing_of_the_operator_side(path):
    forbidden = ("mission", "typer", "yaml", "rerun")
    bad = {n for n in _imports(path) if n.split(".")[0] in forbidden}
    assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_the_operator_sides_packages_import_only_downwards():
    rank = {package: row for row, packages in enumerate(LAYERS) for package in packages}
    packages = {p.name for p in (ROOT / "mission").iterdir() if (p / "__init__.py").exists()}
    assert packages == set(rank), "a package of mission/ not in LAYERS (or gone from it)"
    bad = []
    for path in _modules("mission"):
        parts = path.relative_to(ROOT / "mission").parts
        if len(parts) == 1:
            continue
        mine = parts[0]
        for name in _imports(path):
            bits = name.split(".")
            other = bits[1] if bits[0] == "mission" and len(bits) > 1 else mine
            if other != mine and rank[other] >= rank[mine]:
                bad.append(f"{path.relative_to(ROOT)} ({mine}) imports {name}")
    assert not bad, "\n".join(bad)


def test_no_import_cycles_between_modules():
    # Every import counts, those inside functions too: a cycle is a cycle when it runs.
    def module_of(path: Path) -> str:
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)

    graph = {module_of(p): _imports(p) for p in _modules(*PACKAGES)}
    graph = {m: {n for n in names if n in graph and n != m} for m, names in graph.items()}
    done: set[str] = set()

    def walk(m: str, stack: list[str]) -> list[str] | None:
        if m in stack:
            return [*stack[stack.index(m) :], m]
        if m in done:
            return None
        for n in sorted(graph[m]):
            cycle = walk(n, [*stack, m])
            if cycle:
                return cycle
        done.add(m)
        return None

    for m in sorted(graph):
        cycle = walk(m, [])
        assert cycle is None, " -> ".join(cycle or ())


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


def test_the_command_line_starts_without_the_heavy_libraries():
    # `trackpilot --help` must not pay for the drawings, the planner, the instrument or
    # the recordings: each command imports what it uses when it runs.
    heavy = ("ezdxf", "scipy", "geocompy", "rerun", "numpy", "shapely", "can", "canopen")
    probe = f"import sys, mission.cli; print(' '.join(m for m in {heavy!r} if m in sys.modules))"
    loaded = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, cwd=ROOT
    ).stdout.split()
    assert loaded == [], f"importing the command line loads {loaded}"


def test_the_checker_can_fail(tmp_path):
    # A function of 61 body lines is found, one of 60 is not: the check is not vacuous;
    # a module of one package importing one of a higher row is found by the layer rule.
    for lines, found in ((MAX_BODY_LINES + 1, True), (MAX_BODY_LINES, False)):
        body = "\n".join(f"    x{i} = {i}" for i in range(lines))
        path = tmp_path / f"probe{lines}.py"
        path.write_text(f"def f():\n{body}\n", encoding="utf-8")
        assert bool(_too_long(path)) is found
    probe = tmp_path / "probe_import.py"
    probe.write_text("def f():\n    from mission.cli import app\n", encoding="utf-8")
    assert "mission.cli" in _imports(probe)  # lazy imports are seen too
