"""validate's desk estimate of each station's accuracy: never kinder than the simulator."""

import json
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from mission.cli import app
from mission.plan import parse_plan
from mission.plan.accuracy import desk_accuracy
from mission.plan.geometry import trace_route
from vehicle.params import GeometryParams

ROOT = Path(__file__).parents[3]
OFFICE = ROOT / "plans" / "office-floor.yaml"
runner = CliRunner()

SITE = """plan: 1
name: desk
site:
  boundary: [[-200, -200], [200, -200], [200, 200], [-200, 200]]
{extra}
start: {{x: 0, y: 0, heading: {heading}}}
route:
{route}
"""
LANDMARKS = """  landmarks:
    - {id: W, mark: [20.5, 4.5]}
    - {id: E, mark: [23.5, 4.0]}"""


def radii(route: list[str], heading: int = 0, extra: str = "") -> list[float]:
    text = SITE.format(route="\n".join(f"  - {r}" for r in route), heading=heading, extra=extra)
    result = parse_plan(text)
    assert result.plan is not None, result.findings
    desk = desk_accuracy(result.plan, trace_route(result.plan, GeometryParams()))
    return [d.radius95_m for d in desk.values()]


moves = st.lists(
    st.one_of(
        st.floats(-15, 15).filter(lambda d: abs(d) > 0.05).map(lambda d: f"line: {d:.2f}"),
        st.sampled_from(["turn: left", "turn: right"]),
    ),
    min_size=1,
    max_size=8,
)


@settings(max_examples=40, deadline=None)
@given(moves, st.sampled_from([90, 180, 270]))
def test_the_estimate_does_not_depend_on_which_way_the_site_faces(route, heading):
    stations = [*route, "station: {id: A}"]
    assert radii(stations, heading) == pytest.approx(radii(stations, 0), rel=1e-9, abs=1e-12)


@settings(max_examples=40, deadline=None)
@given(moves)
def test_mirrored_routes_are_as_accurate(route):
    mirrored = [
        m.replace("left", "x").replace("right", "left").replace("x", "right") for m in route
    ]
    stations = [*route, "station: {id: A}"]
    assert radii(stations) == pytest.approx(
        radii([*mirrored, "station: {id: A}"]), rel=1e-9, abs=1e-12
    )


@settings(max_examples=40, deadline=None)
@given(st.floats(0.1, 30), st.floats(0.1, 30))
def test_a_longer_line_leaves_a_larger_error(a, b):
    short, long = sorted((a, b))
    assert (
        radii([f"line: {short}", "station: {id: A}"])[0]
        <= radii([f"line: {long}", "station: {id: A}"])[0]
    )


def test_heading_error_is_carried_coherently():
    # A 10 m line then a turn and another 10 m: the lateral error of the first leg's
    # heading error grows with the second leg, far beyond adding the legs in quadrature.
    one = radii(["line: 10", "station: {id: A}"])[0]
    two = radii(["line: 10", "turn: left", "line: 10", "station: {id: B}"])[0]
    assert two > 2.5 * one


def test_a_check_leaves_the_sightings_error():
    route = ["line: 20", "turn: left", "line: 1", "check: {landmarks: [W, E]}", "station: {id: A}"]
    before, after = radii(route[:3] + route[4:]), radii(route, extra=LANDMARKS)
    assert before[0] > 0.5 and after[0] < 0.01


def test_the_desk_estimate_is_never_kinder_than_the_simulator(office_floor_prediction):
    plan, checked, prediction = office_floor_prediction
    desk = desk_accuracy(plan, checked.items)
    for s in prediction.stations:
        radius = desk[s.id].radius95_m
        # At or above the simulated p95, and not uselessly so.
        assert s.p95_error_m <= radius <= 1.6 * s.p95_error_m + 0.03, s.id


def test_validate_warns_of_every_station_the_simulator_says_misses(office_floor_prediction):
    _, _, prediction = office_floor_prediction
    result = runner.invoke(app, ["validate", str(OFFICE), "--json"])
    assert result.exit_code == 0, result.output
    warned = {
        f["message"].split()[1]
        for f in json.loads(result.output)["findings"]
        if "may miss its" in f["message"]
    }
    missing = {s.id for s in prediction.stations if s.p_within_tolerance < 0.95}
    assert missing and missing <= warned
    # And it leaves alone the station the simulator puts within: S1, at the start.
    assert "S1" not in warned
