"""The as-built report of a bundled run: CSV, DXF, and an HTML page rendered in headless
Chromium (the screenshot looked at: the site picture and the stations' rows are there)."""

import csv
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from ezdxf.filemanagement import readfile
from typer.testing import CliRunner

from mission.cli import app
from tests.mission.png_helpers import read_png
from tests.system_packages import CHROMIUM, needs_chromium

ROOT = Path(__file__).parents[3]
PLAN = ROOT / "plans" / "tight-room-door.yaml"
runner = CliRunner()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "run"
    args = ["run", str(PLAN), "--total-station", "sim", "--no-record", "--out", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    return out


def test_the_csv_is_the_runs_stations_with_their_evidence(run_dir, tmp_path):
    result = runner.invoke(app, ["report", str(run_dir), "--csv", str(tmp_path / "ab.csv")])
    assert result.exit_code == 0, result.output
    rows = list(csv.DictReader((tmp_path / "ab.csv").open(encoding="utf-8")))
    stations = json.loads((run_dir / "report.json").read_text("utf-8"))["stations"]
    assert [r["station"] for r in rows] == [s["id"] for s in stations] == ["P1", "P2", "L1"]
    for row, s in zip(rows, stations, strict=True):
        assert float(row["estimated_x_m"]) == pytest.approx(s["estimated"]["x_m"], abs=1e-4)
        assert float(row["planned_y_m"]) == pytest.approx(s["planned"]["y_m"], abs=1e-4)
        assert float(row["true_x_m"]) == pytest.approx(s["measured"]["x_m"], abs=1e-4)
        assert row["verdict"] == "within" and row["work"] == "done"
    # Without an output the table goes to the terminal.
    printed = runner.invoke(app, ["report", str(run_dir)])
    assert printed.exit_code == 0 and printed.output.splitlines()[0].startswith("station,")


def test_the_dxf_holds_each_station_as_a_point_with_attributes(run_dir, tmp_path):
    out = tmp_path / "ab.dxf"
    result = runner.invoke(app, ["report", str(run_dir), "--dxf", str(out)])
    assert result.exit_code == 0, result.output
    doc = readfile(out)
    inserts = doc.modelspace().query('INSERT[layer=="TRACKPILOT-AS-BUILT"]')
    found = {i.get_attrib_text("ID"): i for i in inserts}
    assert sorted(found) == ["L1", "P1", "P2"]
    p1 = found["P1"]
    assert p1.get_attrib_text("VERDICT") == "within"
    assert abs(p1.dxf.insert.x - 9.05) < 0.05 and abs(p1.dxf.insert.y - 8.2) < 0.05


@needs_chromium
def test_the_html_page_renders_in_headless_chromium(run_dir, tmp_path):
    page = tmp_path / "ab.html"
    result = runner.invoke(app, ["report", str(run_dir), "--html", str(page)])
    assert result.exit_code == 0, result.output
    text = page.read_text("utf-8")
    assert "<svg" in text and text.count('<tr class="within">') == 3
    chromium = CHROMIUM
    assert chromium, "the report's page test needs Chromium (Debian: apt-get install chromium)"
    png = tmp_path / "ab.png"
    subprocess.run(
        [
            chromium,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--window-size=900,900",
            f"--screenshot={png}",
            page.as_uri(),
        ],
        check=True,
        capture_output=True,
        timeout=120,
    )
    image = read_png(png)[:, :, :3].astype(int)
    h, w, _ = image.shape
    assert (h, w) == (900, 900)

    def share(rgb, tol=6):
        return float(np.mean(np.all(np.abs(image - np.array(rgb)) <= tol, axis=2)))

    # The site picture: its purple boundary and blue route; the table: 'within' rows green.
    assert share((123, 63, 160), 30) > 0.0005 or share((31, 95, 168), 20) > 0.0005
    assert share((223, 243, 223)) > 0.005
    assert share((255, 255, 255)) < 0.9  # not a blank page


def test_a_directory_that_is_not_a_run_is_refused(tmp_path):
    result = runner.invoke(app, ["report", str(tmp_path)])
    assert result.exit_code == 1 and "run.json is missing" in result.output
    result = runner.invoke(app, ["report", str(tmp_path / "nothing")])
    assert result.exit_code == 1 and "not a directory" in result.output
