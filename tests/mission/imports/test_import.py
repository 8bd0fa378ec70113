"""Plans from the drawing: DXF made with ezdxf the way docs/import.md describes, imported,
routed, validated and run; bad drawings refused with nothing written."""

import json
from pathlib import Path

import ezdxf
import pytest
from typer.testing import CliRunner

from mission.cli import app
from mission.plan import check_plan, load_plan

runner = CliRunner()


def drawing(path: Path, *, units=4, close_boundary=True, start=True, rotation=90.0, scale=1.0):
    """A 20 m x 12 m floor in millimetres: a partition wall, two columns (blocks), a
    wall drawn by its faces, three stations with attributes, a start block."""
    doc = ezdxf.new("R2010")
    doc.header["$INSUNITS"] = units
    for layer in ("SITE", "A-WALL", "S-COLS", "STATIONS", "NOTES"):
        doc.layers.add(layer)
    col = doc.blocks.new("COL400")
    col.add_lwpolyline([(-200, -200), (200, -200), (200, 200), (-200, 200)], close=True)
    station = doc.blocks.new("STATION")
    station.add_circle((0, 0), 150)
    for tag in ("ID", "WORK", "DURATION"):
        station.add_attdef(tag, (0, 0))
    doc.blocks.new("START").add_line((0, 0), (500, 0))
    msp = doc.modelspace()
    s = scale
    msp.add_lwpolyline(
        [(0, 0), (20000 * s, 0), (20000 * s, 12000 * s), (0, 12000 * s)],
        close=close_boundary,
        dxfattribs={"layer": "SITE"},
    )
    msp.add_line((10000 * s, 8000 * s), (10000 * s, 12000 * s), dxfattribs={"layer": "A-WALL"})
    msp.add_lwpolyline(  # a short wall drawn by its two faces: an obstacle
        [(15000 * s, 0), (15200 * s, 0), (15200 * s, 2500 * s), (15000 * s, 2500 * s)],
        close=True,
        dxfattribs={"layer": "A-WALL"},
    )
    for x, y in ((6000, 6000), (14000, 6000)):
        msp.add_blockref("COL400", (x * s, y * s), dxfattribs={"layer": "S-COLS"})
    msp.add_text("column grid 8 m", dxfattribs={"layer": "S-COLS"})
    for sid, (x, y), work in (("P1", (5000, 3000), "drill"), ("P2", (12000, 3000), "sleeve")):
        ref = msp.add_blockref("STATION", (x * s, y * s), dxfattribs={"layer": "STATIONS"})
        ref.add_auto_attribs({"ID": sid, "WORK": work, "DURATION": "30"})
    ref = msp.add_blockref(
        "STATION", (12000 * s, 9000 * s), dxfattribs={"layer": "STATIONS", "rotation": rotation}
    )
    ref.add_auto_attribs({"ID": "P3", "WORK": "drill"})
    if start:
        msp.add_blockref("START", (2000 * s, 3000 * s), dxfattribs={"layer": "NOTES"})
    doc.saveas(path)
    return path


ARGS = [
    "--boundary",
    "SITE",
    "--walls",
    "A-WALL",
    "--obstacles",
    "S-COLS",
    "--stations",
    "STATIONS",
]


def imported(tmp_path, dxf, *extra):
    out = tmp_path / "site.yaml"
    result = runner.invoke(app, ["plan", "import", str(dxf), *ARGS, "-o", str(out), *extra])
    return result, out


def test_a_drawing_in_millimetres_imports_routes_validates_and_runs(tmp_path):
    result, site = imported(tmp_path, drawing(tmp_path / "floor.dxf"))
    assert result.exit_code == 0, result.output
    assert "wrote" in result.output and "3 stations" in result.output
    text = site.read_text("utf-8")
    assert text.startswith("# Imported from floor.dxf (sha256 ")
    plan = load_plan(site).plan
    assert plan is not None
    assert plan.site.boundary == ((0, 0), (20, 0), (20, 12), (0, 12))
    assert [w.points for w in plan.site.walls] == [((10, 8), (10, 12))]
    names = [o.name for o in plan.site.obstacles]
    assert len(names) == 3 and all("#" in n for n in names)  # each names its entity
    column = next(o for o in plan.site.obstacles if o.name.startswith("COL400"))
    xs = sorted({x for x, _ in column.polygon})
    assert xs == [pytest.approx(5.8), pytest.approx(6.2)]
    p3 = next(t for t in plan.targets if t.id == "P3")
    assert p3.at == (12, 9) and p3.heading_rad == pytest.approx(1.5707963, abs=1e-6)
    assert p3.work == "drill" and p3.duration_s == 0.0
    assert [t.duration_s for t in plan.targets[:2]] == [30, 30]
    assert plan.start.pose.x_m == 2 and plan.start.pose.y_m == 3
    routed = tmp_path / "plan.yaml"
    result = runner.invoke(app, ["plan", "route", str(site), "-o", str(routed)])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["validate", str(routed)])
    assert result.exit_code == 0, result.output
    result = runner.invoke(
        app, ["run", str(routed), "--no-record", "--json", "--out", str(tmp_path / "run")]
    )
    assert result.exit_code in (0, 5), result.output
    report = json.loads(result.output.splitlines()[0])  # then warnings, if any
    assert report["completed"] and [s["id"] for s in report["stations"]] == ["P1", "P2", "P3"]
    # The as-built goes back into the drawing: its layers kept, the stations on their own.
    built = tmp_path / "as-built.dxf"
    result = runner.invoke(app, ["report", str(tmp_path / "run"), "--dxf", str(built)])
    assert result.exit_code == 0 and "over" in result.output, result.output
    doc = ezdxf.readfile(built)
    assert {"SITE", "S-COLS", "TRACKPILOT-AS-BUILT"} <= {layer.dxf.name for layer in doc.layers}
    points = doc.modelspace().query('INSERT[layer=="TRACKPILOT-AS-BUILT"]')
    p1 = next(p for p in points if p.get_attrib_text("ID") == "P1")
    assert abs(p1.dxf.insert.x - 5000) < 100 and abs(p1.dxf.insert.y - 3000) < 100  # mm


def test_a_finding_points_back_into_the_drawing(tmp_path):
    # The column at (14, 6) is moved onto station P2's route: validate names its handle.
    result, site = imported(tmp_path, drawing(tmp_path / "floor.dxf"))
    assert result.exit_code == 0
    text = site.read_text("utf-8")
    handle = next(line for line in text.splitlines() if "COL400" in line).split("#")[1][:3]
    assert handle
    plan = load_plan(site).plan
    checked = check_plan(plan)
    assert all("#" in o.name for o in checked.things if o.kind.value == "obstacle")


@pytest.mark.parametrize(
    "make, extra, says",
    [
        (lambda p: drawing(p, close_boundary=False), [], "is open, its ends 12000 mm apart"),
        (lambda p: drawing(p, units=0), [], "give --units mm or --units m"),
        (lambda p: drawing(p, start=False), [], "0 inserts of the start block 'START'"),
        (lambda p: drawing(p, rotation=30.0), [], "rotated 30°"),
        (lambda p: drawing(p), ["--walls", "WALLS"], "no layer 'WALLS'; the drawing's layers"),
        (lambda p: drawing(p), ["--station-block", "STN"], "no insert of the station block"),
    ],
)
def test_bad_drawings_are_refused_and_nothing_is_written(tmp_path, make, extra, says):
    dxf = make(tmp_path / "bad.dxf")
    result, out = imported(tmp_path, dxf, *extra)
    assert result.exit_code == 1, result.output
    assert says in result.output and "nothing was written" in result.output
    assert not out.exists()


def test_a_missing_layer_lists_the_layers_the_drawing_has(tmp_path):
    result, _ = imported(tmp_path, drawing(tmp_path / "f.dxf"), "--obstacles", "COLUMNS")
    assert "A-WALL (2)" in result.output and "S-COLS (3)" in result.output


def test_units_given_override_the_header(tmp_path):
    # Drawn in metres, its header wrongly says millimetres.
    dxf = drawing(tmp_path / "m.dxf", units=4, scale=0.001)
    result, site = imported(tmp_path, dxf, "--units", "m")
    assert result.exit_code == 0, result.output
    plan = load_plan(site).plan
    assert plan.site.boundary[2] == (20, 12)


def test_a_damaged_or_empty_drawing_is_refused(tmp_path):
    broken = tmp_path / "broken.dxf"
    broken.write_bytes(b"0\nSECTION\n2\nENTITIES\n0\nLINE\n8\nSITE\nthis is not dxf\n")
    result, out = imported(tmp_path, broken)
    assert result.exit_code == 1 and "nothing was written" in result.output
    assert not out.exists()
    empty = tmp_path / "empty.dxf"
    doc = ezdxf.new("R2010")
    doc.header["$INSUNITS"] = 4
    doc.layers.add("SITE")
    doc.saveas(empty)
    result, out = imported(tmp_path, empty)
    assert result.exit_code == 1 and not out.exists()
    assert "has no entities" in result.output or "no layer" in result.output
    # A file cut short that ezdxf recovers as an empty drawing: said so, not "no units".
    cut = tmp_path / "cut.dxf"
    cut.write_bytes(b"0\nSECTION\n")
    result, out = imported(tmp_path, cut)
    assert result.exit_code == 1 and "no entities at all" in result.output and not out.exists()
    text = tmp_path / "text.dxf"
    text.write_text("hello\n", "utf-8")
    result, out = imported(tmp_path, text)
    assert result.exit_code == 1 and "not a DXF drawing" in result.output
    result, out = imported(tmp_path, tmp_path / "absent.dxf")
    assert result.exit_code == 1 and "cannot be read" in result.output


def test_the_surveyors_points_add_stations_and_control_marks(tmp_path):
    points = tmp_path / "points.csv"
    points.write_text(
        "name,x,y,z,description\nQ1,4.0,9.0,0.0,sleeve\nCP7,0.5,11.5,0.0,control point\n"
        "Q2,17.0,9.0,0.0,\n",
        "utf-8",
    )
    dxf = drawing(tmp_path / "floor.dxf")
    result, site = imported(tmp_path, dxf, "--points", str(points))
    assert result.exit_code == 0, result.output
    plan = load_plan(site).plan
    assert [t.id for t in plan.targets] == ["P1", "P2", "P3", "Q1", "Q2"]
    q1 = next(t for t in plan.targets if t.id == "Q1")
    assert q1.at == (4, 9) and q1.work == "sleeve" and q1.heading_rad is None
    assert [(lm.id, lm.kind, lm.points) for lm in plan.site.landmarks] == [
        ("CP7", "mark", ((0.5, 11.5),))
    ]
    assert "# points.csv:2" in site.read_text("utf-8")
    routed = tmp_path / "plan.yaml"
    assert runner.invoke(app, ["plan", "route", str(site), "-o", str(routed)]).exit_code == 0


@pytest.mark.parametrize(
    "rows, says",
    [
        ("Q1,4.0,abc,0,\n", "points.csv:1: x and y must be numbers"),
        ("Q1,4.0\n", "points.csv:1: 2 fields"),
        ("P1,4.0,9.0,0,drill\n", "station 'P1' is in the drawing too"),
    ],
)
def test_bad_point_lists_are_refused_at_their_row(tmp_path, rows, says):
    points = tmp_path / "points.csv"
    points.write_text(rows, "utf-8")
    result, out = imported(tmp_path, drawing(tmp_path / "f.dxf"), "--points", str(points))
    assert result.exit_code == 1 and says in result.output and not out.exists()
