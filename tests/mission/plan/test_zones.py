"""Zones: keep-out (the footprint never enters), slow (a speed limit for lines in them),
no-legs (no station in them); read, checked at their line, repaired, compiled, driven."""

import pytest
from typer.testing import CliRunner

from mission.cli import app
from mission.plan import check_plan, compile_plan, parse_plan
from mission.plan.check import keep_out_at
from mission.plan.compile import LineStep
from vehicle.commands import Line
from vehicle.motion import LinearMove
from vehicle.params import ControllerParams
from vehicle.pose import Pose
from vehicle.protocol import ProtocolError, decode_command, encode_command

runner = CliRunner()

PLAN = """plan: 1
name: Zones
site:
  boundary: [[0, 0], [14, 0], [14, 8], [0, 8]]
  zones:
{zones}
tolerance: 0.20
start: {{x: 2, y: 2, heading: 0}}
route:
  - line: 2.0
  - station: {{id: A, at: [4, 2], work: drill, duration: 8}}
  - line: 8.0
  - station: {{id: B, at: [12, 2], work: drill, duration: 6}}
"""
VOID = "    - {name: slab void, kind: keep-out, polygon: [[6, 1.2], [7, 1.2], [7, 2.8], [6, 2.8]]}"
SCREED = (
    "    - {name: wet screed, kind: slow, speed: 0.03, "
    "polygon: [[9, 0], [10.5, 0], [10.5, 4], [9, 4]]}"
)
DUCT = (
    "    - {name: duct, kind: no-legs, polygon: [[3.5, 1.5], [4.5, 1.5], [4.5, 2.5], [3.5, 2.5]]}"
)


def plan_of(*zones):
    loaded = parse_plan(PLAN.format(zones="\n".join(zones)))
    return loaded


def test_a_keep_out_zone_crossed_by_the_route_is_an_error_at_the_zones_line():
    loaded = plan_of(VOID)
    errors = [f for f in check_plan(loaded.plan).findings if f.severity == "error"]
    at_zone = [f for f in errors if f.line == 6]
    assert at_zone and "keep-out zone 'slab void' is entered by route item 3" in at_zone[0].message
    assert any(f.line == 12 and "hits keep-out zone 'slab void'" in f.message for f in errors)


def test_plan_optimise_routes_around_a_keep_out_zone(tmp_path):
    path = tmp_path / "zones.yaml"
    path.write_text(PLAN.format(zones=VOID), "utf-8")
    out = tmp_path / "repaired.yaml"
    result = runner.invoke(app, ["plan", "optimise", str(path), "-o", str(out)])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["validate", str(out)])
    assert result.exit_code == 0, result.output
    assert "slab void" in out.read_text("utf-8")  # the zone kept, the route around it


def test_a_slow_zone_lowers_the_compiled_speed_of_the_lines_that_enter_it():
    loaded = plan_of(SCREED)
    checked = check_plan(loaded.plan)
    assert not [f for f in checked.findings if f.severity == "error"]
    lines = [s for s in compile_plan(loaded.plan, checked.items) if isinstance(s, LineStep)]
    assert [s.command.speed_mps for s in lines] == [None, 0.03]
    assert lines[1].describe() == "line +8 m at 0.03 m/s"


def test_the_vehicle_drives_a_limited_line_no_faster_than_its_limit():
    p = ControllerParams()
    for limit in (None, 0.03):
        move = LinearMove(
            1.0, Pose(0, 0, 0), p.linear, p.geometry.track_distance_m, speed_limit_mps=limit
        )
        fastest = 0.0
        for k in range(200):
            orders = move.step(
                pose=Pose(0, 0, 0), left_mps=0.0, right_mps=0.0, elapsed_s=0.05 * k, dt_s=0.05
            )
            if orders is not None:
                fastest = max(fastest, abs(orders.left_mps), abs(orders.right_mps))
        cruise = p.linear.cruise_speed_mps if limit is None else limit
        assert cruise * 0.9 < fastest <= cruise * 1.3  # the heading hold adds a little


def test_a_limited_line_crosses_the_link_with_its_speed():
    line = Line(2.5, Pose(1, 2, 0), 0.03)
    assert decode_command(encode_command(line)) == line
    assert decode_command(encode_command(Line(1.0))) == Line(1.0)
    with pytest.raises(ProtocolError, match="speed_mps"):
        decode_command({"kind": "line", "distance_m": 1.0, "speed_mps": -1})


def test_a_station_in_a_no_legs_zone_is_an_error_at_the_zones_line():
    loaded = plan_of(DUCT)
    errors = [f for f in check_plan(loaded.plan).findings if f.severity == "error"]
    assert [(f.line, "station A (line" in f.message) for f in errors] == [(6, True)]


@pytest.mark.parametrize(
    "zone, says",
    [
        ("    - {name: z, kind: fast, polygon: [[0, 0], [1, 0], [1, 1]]}", "kind must be one of"),
        ("    - {name: z, kind: slow, polygon: [[0, 0], [1, 0], [1, 1]]}", "needs speed"),
        (
            "    - {name: z, kind: keep-out, speed: 0.02, polygon: [[0, 0], [1, 0], [1, 1]]}",
            "only a slow zone",
        ),
        (
            "    - {name: z, kind: slow, speed: 0.5, polygon: [[0, 0], [1, 0], [1, 1]]}",
            "at most 0.07",
        ),
        ("    - {name: z, kind: keep-out, polygon: [[0, 0], [1, 0]]}", "at least 3 points"),
    ],
)
def test_bad_zones_are_errors_at_their_line(zone, says):
    loaded = plan_of(zone)
    assert loaded.plan is None
    assert any(f.line == 6 and says in f.message for f in loaded.findings), loaded.findings


def test_a_run_refuses_to_start_with_the_vehicle_in_a_keep_out_zone(tmp_path):
    start_in = PLAN.format(zones=VOID).replace(
        "{x: 2, y: 2, heading: 0}", "{x: 6.5, y: 2, heading: 0}"
    )
    path = tmp_path / "inside.yaml"
    path.write_text(start_in, "utf-8")
    result = runner.invoke(app, ["run", str(path), "--no-record", "--out", str(tmp_path / "r")])
    assert result.exit_code == 1
    assert "keep-out zone 'slab void'" in result.output and "nothing was sent" in result.output


def test_the_keep_out_zone_a_footprint_stands_in_is_found():
    # What `run` refuses to start or resume from (the start, or the checkpoint's estimate).
    plan = plan_of(VOID).plan
    zone = keep_out_at(plan, Pose(6.5, 2.0, 0.0))
    assert zone is not None and zone.name == "slab void"
    assert keep_out_at(plan, Pose(7.9, 2.0, 0.0)) is not None  # the footprint's rear in it
    assert keep_out_at(plan, Pose(2.0, 2.0, 0.0)) is None


def test_the_recording_and_the_svg_draw_the_zones(tmp_path):
    from mission.files.replay import summarise

    path = tmp_path / "zones.yaml"
    path.write_text(
        PLAN.format(
            zones="\n".join(
                [
                    SCREED,
                    DUCT.replace(
                        "3.5, 1.5], [4.5, 1.5], [4.5, 2.5], [3.5, 2.5",
                        "1, 6], [2, 6], [2, 7], [1, 7",
                    ),
                ]
            )
        ),
        "utf-8",
    )
    out = tmp_path / "run"
    result = runner.invoke(app, ["run", str(path), "--out", str(out)])
    assert result.exit_code in (0, 5), result.output
    assert "/site/plan/zones" in summarise(out / "recording.rrd").entities
    svg = tmp_path / "zones.svg"
    assert runner.invoke(app, ["plan", "show", str(path), "--svg", str(svg)]).exit_code == 0
    text = svg.read_text("utf-8")
    assert "wet screed (slow 0.03 m/s)" in text and "duct (no-legs)" in text
