"""The potential-field planner: `plan optimise` and `plan route`."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from mission.cli import app
from mission.plan import check_plan, load_plan, parse_plan
from mission.plan.check import site_geometry
from mission.plan.geometry import footprint, trace_route
from mission.plan.model import StationItem
from mission.planner.field import SiteField
from mission.planner.params import PlannerParams
from mission.planner.planner import PlanningError, optimise_plan, route_plan
from mission.planner.writer import splice_route
from vehicle.params import GeometryParams

ROOT = Path(__file__).parents[3]
DRAFTS = ROOT / "plans" / "drafts"
EXAMPLES = sorted((ROOT / "plans").glob("*.yaml"))
COLLIDING = sorted(p for p in DRAFTS.glob("*.yaml") if "stations" not in p.stem)
runner = CliRunner()


def _valid(text: str):
    loaded = parse_plan(text)
    assert loaded.plan is not None, [f.message for f in loaded.findings]
    checked = check_plan(loaded.plan)
    assert checked.valid, [f.format("out") for f in checked.findings if f.severity == "error"]
    return loaded.plan, checked


def _station_poses(plan):
    items = trace_route(plan, GeometryParams())
    return [
        (g.item.id, round(g.after.x_m, 4), round(g.after.y_m, 4), round(g.after.heading_rad, 6))
        for g in items
        if isinstance(g.item, StationItem)
    ]


def _site_text(stations: str, extra_site: str = "", start: str = "{x: 2, y: 2, heading: 0}"):
    return (
        "plan: 1\nname: test site\nsite:\n"
        "  boundary: [[0, 0], [30, 0], [30, 20], [0, 20]]\n"
        f"{extra_site}"
        f"start: {start}\n"
        f"stations:\n{stations}"
    )


# --- optimise ----------------------------------------------------------------------


@pytest.mark.parametrize("path", COLLIDING, ids=lambda p: p.stem)
def test_optimise_repairs_each_colliding_draft(path):
    source = path.read_text()
    plan = load_plan(path).plan
    assert not check_plan(plan).valid  # the draft really collides
    outcome = optimise_plan(plan, source)
    new_plan, checked = _valid(outcome.text)
    assert checked.summary.min_clearance_m >= new_plan.vehicle.clearance_m
    assert outcome.before["errors"] > 0 and outcome.after["valid"]
    # The stations, their order and their fixed positions are the operator's.
    fixed = [(s.id, s.at) for s in plan.stations]
    assert [(s.id, s.at) for s in new_plan.stations] == fixed
    for (sid, x, y, _), (_, at) in zip(_station_poses(new_plan), fixed, strict=True):
        if at is not None:
            assert math.hypot(x - at[0], y - at[1]) < 1e-3, sid
    # The operator's comments on the site are still there.
    assert source.splitlines()[0] in outcome.text


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_optimise_keeps_stations_of_valid_examples(path):
    plan = load_plan(path).plan
    outcome = optimise_plan(plan, path.read_text(), fewer_turns=True)
    new_plan, checked = _valid(outcome.text)
    assert _station_poses(new_plan) == _station_poses(plan)
    before = check_plan(plan).summary.min_clearance_m
    assert checked.summary.min_clearance_m >= min(before, new_plan.vehicle.clearance_m) - 1e-3
    assert outcome.after["turns"] <= outcome.before["turns"]


def test_fewer_turns_merges_the_needless_weave():
    path = DRAFTS / "zigzag-hall.yaml"
    plan = load_plan(path).plan
    kept = optimise_plan(plan, path.read_text())
    merged = optimise_plan(plan, path.read_text(), fewer_turns=True)
    assert kept.after["turns"] == 4  # relaxed around the column, turns kept
    assert merged.after["turns"] == 0
    assert merged.after["length_m"] < kept.after["length_m"]


def test_relaxation_raises_clearance_without_new_turns():
    path = DRAFTS / "colliding-warehouse.yaml"
    plan = load_plan(path).plan
    outcome = optimise_plan(plan, path.read_text())
    assert [lp.action for lp in outcome.legs].count("relaxed") == 1
    assert outcome.after["turns"] == outcome.before["turns"]
    assert outcome.after["min_clearance_m"] > 0.5


@settings(max_examples=12)
@given(
    shift=st.floats(min_value=-2.5, max_value=1.0),
    climb=st.floats(min_value=2.0, max_value=3.4),
)
def test_optimise_never_moves_stations(shift, climb):
    # The warehouse draft with the operator's turn point and climb moved about.
    source = (DRAFTS / "colliding-warehouse.yaml").read_text()
    first = 4.8 + shift
    source = source.replace("  - line: 4.8\n", f"  - line: {first:.3f}\n")
    source = source.replace("  - line: 2.7\n", f"  - line: {climb:.3f}\n")
    source = source.replace("  - line: 5.1\n", f"  - line: {first + 0.3:.3f}\n")
    source = source.replace(
        "at: [20.0, 13.0], heading: 180", f"at: [20.0, {10.3 + climb:.3f}], heading: 180"
    ).replace("at: [8.0, 13.0]", f"at: [8.0, {10.3 + climb:.3f}]")
    plan = parse_plan(source).plan
    assert plan is not None
    try:
        outcome = optimise_plan(plan, source)
    except PlanningError as exc:
        # Only a station that no route can reach with the clearance may be refused.
        assert "cannot be reached" in str(exc)
        return
    new_plan, _ = _valid(outcome.text)
    assert _station_poses(new_plan) == _station_poses(plan)


# --- route ---------------------------------------------------------------------------


def test_route_a_stations_only_draft_in_both_orders():
    path = DRAFTS / "parking-deck-stations.yaml"
    plan = load_plan(path).plan
    given_order = route_plan(plan, path.read_text())
    best = route_plan(plan, path.read_text(), order="best")
    for outcome in (given_order, best):
        new_plan, _ = _valid(outcome.text)
        assert sorted(s.id for s in new_plan.stations) == sorted(s.id for s in plan.targets)
        for s in new_plan.stations:
            target = next(t for t in plan.targets if t.id == s.id)
            assert s.at == target.at
            if target.heading_rad is not None:
                assert s.heading_rad == pytest.approx(target.heading_rad)
    assert given_order.order == [s.id for s in plan.targets]
    assert best.after["length_m"] < given_order.after["length_m"]
    assert best.after["turns"] <= given_order.after["turns"]


def test_u_shaped_trap_is_escaped():
    text = _site_text(
        "  - {id: BEHIND, at: [22, 10], heading: 0}\n",
        "  walls:\n    - [[8, 5], [16, 5], [16, 15], [8, 15]]\n",
        start="{x: 10, y: 10, heading: 0}",
    )
    outcome = route_plan(parse_plan(text).plan, text)
    _valid(outcome.text)
    assert outcome.after["turns"] == 4
    assert outcome.after["reversals"] <= 1


def test_station_behind_a_closed_wall_is_unreachable():
    text = _site_text(
        "  - {id: NEAR, at: [10, 10], heading: 0}\n  - {id: LOCKED, at: [24, 10]}\n",
        "  walls:\n    - [[18, 0], [18, 20]]\n",
        start="{x: 3, y: 10, heading: 0}",
    )
    with pytest.raises(PlanningError, match=r"station LOCKED \(line \d+\) cannot be reached"):
        route_plan(parse_plan(text).plan, text)


def test_unreachable_station_exits_non_zero_with_the_reason(tmp_path):
    site = tmp_path / "site.yaml"
    site.write_text(
        _site_text(
            "  - {id: LOCKED, at: [24, 10]}\n",
            "  walls:\n    - [[18, 0], [18, 20]]\n",
        )
    )
    result = runner.invoke(app, ["plan", "route", str(site), "-o", str(tmp_path / "out.yaml")])
    assert result.exit_code == 1
    assert "station LOCKED" in result.output and "walled off" in result.output
    assert not (tmp_path / "out.yaml").exists()


def test_station_inside_an_obstacle_is_reported():
    text = _site_text(
        "  - {id: IN, at: [15, 10]}\n",
        "  obstacles:\n    - {name: pallet, polygon: [[14, 9], [16, 9], [16, 11], [14, 11]]}\n",
    )
    with pytest.raises(PlanningError, match=r"station IN .*closer than"):
        route_plan(parse_plan(text).plan, text)


def _cluttered(seed: int) -> str:
    """A site with a known feasible route: obstacles scattered clear of its footprint."""
    rng = np.random.default_rng(seed)
    geometry = GeometryParams()
    # The known route: a lawnmower of lines and turns through the middle of the floor.
    route = ["line: 6", "turn: left", "line: 4", "turn: right", "line: 8", "turn: right"]
    route += ["line: 4", "turn: left", "line: 5"]
    known = "plan: 1\nname: known\nsite:\n  boundary: [[0, 0], [40, 0], [40, 30], [0, 30]]\n"
    known += "start: {x: 3, y: 8, heading: 0}\nroute:\n" + "".join(f"  - {r}\n" for r in route)
    plan = parse_plan(known).plan
    items = trace_route(plan, geometry)
    swept = shapely.union_all(np.concatenate([g.hulls for g in items]))
    keep_out = swept.buffer(0.2 + 0.35)
    obstacles = []
    while len(obstacles) < 60:
        x, y = rng.uniform(1, 39), rng.uniform(1, 29)
        w, h = rng.uniform(0.3, 1.5, size=2)
        box = shapely.box(x, y, x + w, y + h)
        if not box.intersects(keep_out) and box.within(shapely.box(0.5, 0.5, 39.5, 29.5)):
            obstacles.append(box)
    poses = [(g.after.x_m, g.after.y_m) for g in items if g.item.index in (2, 4, 8)]
    poses = [(x, y) for x, y in poses]
    text = "plan: 1\nname: cluttered\nsite:\n  boundary: [[0, 0], [40, 0], [40, 30], [0, 30]]\n"
    text += "  obstacles:\n"
    for k, box in enumerate(obstacles):
        x0, y0, x1, y1 = box.bounds
        text += (
            f"    - {{name: o{k}, polygon: [[{x0:.3f}, {y0:.3f}], [{x1:.3f}, {y0:.3f}], "
            f"[{x1:.3f}, {y1:.3f}], [{x0:.3f}, {y1:.3f}]]}}\n"
        )
    text += "start: {x: 3, y: 8, heading: 0}\nstations:\n"
    for k, (x, y) in enumerate(poses):
        text += f"  - {{id: S{k + 1}, at: [{x:.4f}, {y:.4f}]}}\n"
    return text


@pytest.mark.parametrize("seed", range(8))
def test_seeded_cluttered_sites_with_a_known_route_are_routed(seed):
    text = _cluttered(seed)
    plan = parse_plan(text).plan
    assert plan is not None
    outcome = route_plan(plan, text)
    new_plan, checked = _valid(outcome.text)
    assert [s.id for s in new_plan.stations] == ["S1", "S2", "S3"]
    assert checked.summary.min_clearance_m >= 0.2


def test_field_clearance_matches_the_exact_distance():
    text = _site_text(
        "  - {id: A, at: [10, 10]}\n",
        "  obstacles:\n    - {name: box, polygon: [[14, 9], [16, 9], [16, 11], [14, 11]]}\n",
    )
    plan = parse_plan(text).plan
    boundary, things, _ = site_geometry(plan)
    field = SiteField(
        boundary, [t.geometry for t in things], plan.vehicle, GeometryParams(), PlannerParams()
    )
    along_x, _ = field.line_clearance_m
    rng = np.random.default_rng(3)
    from vehicle.pose import Pose

    for x, y in rng.uniform([3, 3], [27, 17], size=(40, 2)):
        fp = shapely.Polygon(footprint(Pose(x, y, 0.0), 2.2, 1.3))
        exact = min(fp.distance(things[0].geometry), fp.distance(boundary.exterior))
        if fp.intersects(things[0].geometry) or not fp.within(boundary):
            exact = 0.0
        grid = float(field.sample(along_x, np.array([[x, y]]))[0])
        assert abs(max(grid, 0.0) - exact) < 0.25, (x, y)


# --- the command line and the file -------------------------------------------------


def test_route_and_optimise_from_the_command_line(tmp_path):
    out = tmp_path / "deck.yaml"
    result = runner.invoke(
        app,
        ["plan", "route", str(DRAFTS / "parking-deck-stations.yaml"), "-o", str(out), "--json"],
    )
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert report["after"]["valid"] and len(report["order"]) == 10
    assert runner.invoke(app, ["validate", str(out)]).exit_code == 0
    again = tmp_path / "again.yaml"
    result = runner.invoke(
        app, ["plan", "optimise", str(out), "-o", str(again), "--turn-weight", "9"]
    )
    assert result.exit_code == 0, result.output
    assert "after:  valid" in result.output
    assert runner.invoke(app, ["validate", str(again)]).exit_code == 0


def test_optimise_refuses_a_stations_only_plan(tmp_path):
    out = tmp_path / "o.yaml"
    path = DRAFTS / "parking-deck-stations.yaml"
    result = runner.invoke(app, ["plan", "optimise", str(path), "-o", str(out)])
    assert result.exit_code == 1 and "plan route" in result.output


def test_route_refuses_a_bad_order(tmp_path):
    path = DRAFTS / "parking-deck-stations.yaml"
    result = runner.invoke(app, ["plan", "route", str(path), "-o", "x.yaml", "--order", "fast"])
    assert result.exit_code == 2 and "--order must be" in result.output


def test_splice_keeps_everything_but_the_route():
    source = (
        "# header\nplan: 1\nname: n\nroute:\n  - line: 2\n# column-1 comment inside\n"
        "  - line: 3\n# belongs to tolerance\ntolerance: 0.05\n"
    )
    out = splice_route(source, "route:\n  - line: 5\n", "route")
    assert out == (
        "# header\nplan: 1\nname: n\nroute:\n  - line: 5\n# belongs to tolerance\ntolerance: 0.05\n"
    )


def test_station_names_that_need_quotes_survive():
    text = _site_text(
        '  - {id: "yes", at: [10, 2], heading: 0, work: "drill: 4 holes"}\n'
        '  - {id: "12", at: [20, 2], heading: 0}\n'
    )
    outcome = route_plan(parse_plan(text).plan, text)
    new_plan, _ = _valid(outcome.text)
    assert [s.id for s in new_plan.stations] == ["yes", "12"]
    assert new_plan.stations[0].work == "drill: 4 holes"


def test_fft_correlation_matches_a_direct_sum():
    from mission.planner.field import _correlate

    rng = np.random.default_rng(5)
    image = rng.uniform(size=(23, 31)) > 0.8
    kernel = (rng.uniform(size=(7, 5)) > 0.5).astype(float)
    out = _correlate(image, kernel)
    direct = np.zeros(image.shape)
    for i in range(image.shape[0]):
        for j in range(image.shape[1]):
            for a in range(7):
                for b in range(5):
                    y, x = i + a - 3, j + b - 2
                    if 0 <= y < image.shape[0] and 0 <= x < image.shape[1]:
                        direct[i, j] += image[y, x] * kernel[a, b]
    assert np.allclose(out, direct, atol=1e-4)
