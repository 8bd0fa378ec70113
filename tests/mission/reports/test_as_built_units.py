"""The as-built goes back into the drawing in the drawing's own units and frame, whatever
they are: the site file records them as data (``drawing:``), not in a comment."""

import json
import math

import ezdxf
import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from mission.cli import app
from mission.plan import load_plan
from mission.plan.model import DrawingRef

runner = CliRunner()


def floor(path, code, per_m):
    """A 12 m x 8 m room drawn in a unit of which ``per_m`` make a metre: two stations
    (blocks with attributes) and the start block, nothing else."""
    doc = ezdxf.new("R2010")
    doc.header["$INSUNITS"] = code
    station = doc.blocks.new("STATION")
    station.add_circle((0, 0), 0.15 * per_m)
    for tag in ("ID", "WORK"):
        station.add_attdef(tag, (0, 0))
    doc.blocks.new("START").add_line((0, 0), (0.5 * per_m, 0))
    msp = doc.modelspace()
    msp.add_lwpolyline(
        [(0, 0), (12 * per_m, 0), (12 * per_m, 8 * per_m), (0, 8 * per_m)],
        close=True,
        dxfattribs={"layer": "SITE"},
    )
    for sid, x in (("P1", 5), ("P2", 9)):
        ref = msp.add_blockref("STATION", (x * per_m, 3 * per_m), dxfattribs={"layer": "ST"})
        ref.add_auto_attribs({"ID": sid, "WORK": "drill"})
    msp.add_blockref("START", (2 * per_m, 3 * per_m), dxfattribs={"layer": "NOTES"})
    doc.saveas(path)
    return path


def imported(tmp_path, dxf, *extra):
    site = tmp_path / "site.yaml"
    args = ["plan", "import", str(dxf), "--boundary", "SITE", "--stations", "ST"]
    return runner.invoke(app, [*args, "-o", str(site), *extra]), site


# (INSUNITS, the name the site file records, drawing units in a metre)
UNITS = [(4, "mm", 1000.0), (5, "cm", 100.0), (6, "m", 1.0)]


@pytest.mark.parametrize(("code", "name", "per_m"), UNITS, ids=[u[1] for u in UNITS])
def test_the_as_built_is_in_the_drawings_own_units(tmp_path, code, name, per_m):
    dxf = floor(tmp_path / "floor.dxf", code, per_m)
    result, site = imported(tmp_path, dxf)
    assert result.exit_code == 0, result.output
    plan = load_plan(site).plan
    assert plan is not None and plan.drawing is not None
    assert (plan.drawing.file, plan.drawing.units) == ("floor.dxf", name)
    assert plan.site.boundary == ((0, 0), (12, 0), (12, 8), (0, 8))  # metres inside
    routed = tmp_path / "plan.yaml"
    assert runner.invoke(app, ["plan", "route", str(site), "-o", str(routed)]).exit_code == 0
    run = tmp_path / "run"
    result = runner.invoke(app, ["run", str(routed), "--no-record", "--json", "--out", str(run)])
    assert result.exit_code in (0, 5), result.output
    p1_est = json.loads(result.output.splitlines()[0])["stations"][0]["estimated"]
    built = tmp_path / "as-built.dxf"
    result = runner.invoke(app, ["report", str(run), "--dxf", str(built)])
    assert result.exit_code == 0, result.output
    assert f"over {dxf}" in result.output and f"units ({name})" in result.output
    doc = ezdxf.readfile(built)
    assert doc.header["$INSUNITS"] == code
    p1 = next(
        p
        for p in doc.modelspace().query('INSERT[layer=="TRACKPILOT-AS-BUILT"]')
        if p.get_attrib_text("ID") == "P1"
    )
    # The estimate in the drawing's units, exactly (the run's metres / metres per unit).
    assert p1.dxf.insert.x == pytest.approx(p1_est["x_m"] * per_m, abs=1e-6 * per_m)
    assert p1.dxf.insert.y == pytest.approx(p1_est["y_m"] * per_m, abs=1e-6 * per_m)
    assert abs(p1.dxf.insert.x - 5 * per_m) < 0.05 * per_m  # where the drawing has P1


def test_units_given_at_import_are_the_ones_the_as_built_uses(tmp_path):
    # A header that says millimetres on a centimetre drawing: --units cm corrects it, and
    # the site file keeps what was given, not what the header said.
    dxf = floor(tmp_path / "floor.dxf", 4, 100.0)
    result, site = imported(tmp_path, dxf, "--units", "cm")
    assert result.exit_code == 0, result.output
    plan = load_plan(site).plan
    assert plan is not None and plan.drawing is not None and plan.drawing.units == "cm"
    assert plan.site.boundary == ((0, 0), (12, 0), (12, 8), (0, 8))


def test_without_the_drawing_beside_it_the_as_built_is_a_new_drawing_in_its_units(tmp_path):
    dxf = floor(tmp_path / "floor.dxf", 5, 100.0)
    _, site = imported(tmp_path, dxf)
    routed = tmp_path / "plan.yaml"
    assert runner.invoke(app, ["plan", "route", str(site), "-o", str(routed)]).exit_code == 0
    run = tmp_path / "run"
    result = runner.invoke(app, ["run", str(routed), "--no-record", "--out", str(run)])
    assert result.exit_code in (0, 5), result.output
    dxf.write_bytes(dxf.read_bytes() + b"\n")  # changed since the import: not drawn over
    built = tmp_path / "as-built.dxf"
    result = runner.invoke(app, ["report", str(run), "--dxf", str(built)])
    assert result.exit_code == 0, result.output
    assert "as a new drawing: floor.dxf has changed" in result.output
    doc = ezdxf.readfile(built)
    assert doc.header["$INSUNITS"] == 5 and "SITE" not in {la.dxf.name for la in doc.layers}
    (p1,) = (p for p in doc.modelspace().query("INSERT") if p.get_attrib_text("ID") == "P1")
    assert abs(p1.dxf.insert.x - 500) < 5 and abs(p1.dxf.insert.y - 300) < 5  # cm


def test_a_drawing_section_with_unknown_units_is_an_error_at_its_line(tmp_path):
    site = tmp_path / "site.yaml"
    site.write_text(
        "plan: 1\nname: x\ndrawing:\n  file: a.dxf\n  sha256: abc\n  units: furlong\n"
        "site:\n  boundary: [[0, 0], [10, 0], [10, 10], [0, 10]]\n"
        "start: {at: [2, 2], heading: 0}\nroute:\n  - line: 1\n",
        encoding="utf-8",
    )
    loaded = load_plan(site)
    assert loaded.plan is None
    errors = [f for f in loaded.errors if "furlong" in f.message]
    assert [(e.line, e.column) for e in errors] == [(6, 10)], loaded.findings


@given(
    st.floats(-1e4, 1e4),
    st.floats(-1e4, 1e4),
    st.floats(-180, 180),
    st.sampled_from([0.001, 0.01, 1.0]),
    st.floats(-100, 100),
    st.floats(-100, 100),
)
def test_the_site_frame_maps_into_the_drawing_by_a_rotation_and_a_scale(ox, oy, rot, k, x, y):
    ref = DrawingRef("a.dxf", "", "m", k, (ox, oy), rot)
    dx, dy = ref.to_drawing(x, y)
    # Distances scale by 1 / metres_per_unit; the origin is where the site's (0, 0) is.
    assert math.hypot(dx - ox, dy - oy) == pytest.approx(math.hypot(x, y) / k, abs=1e-6 / k)
    assert ref.to_drawing(0.0, 0.0) == pytest.approx((ox, oy))
    ux, uy = ref.to_drawing(1.0, 0.0)  # the site's x axis lies along the rotation
    assert math.atan2(uy - oy, ux - ox) == pytest.approx(math.radians(rot), abs=1e-9)
