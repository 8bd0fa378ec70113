"""The as-built report of a run: where each station really was, against the plan, with
its evidence (docs/report.md).

Read from the run directory: ``run.json`` (the plan it ran), ``report.json`` (each
station's planned and estimated position, uncertainty, verdict, work and, in
simulation, the truth) and ``run.jsonl`` (the landmark checks and total-station fixes
before each station's legs went down). Written as CSV for the surveyor, DXF for the
drawing office (the stations as points with attributes on a layer of their own, over
the imported drawing when there is one) and a single-file HTML page with the site's
picture and the station table for the site manager.
"""

from __future__ import annotations

import csv
import hashlib
import html
import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ezdxf.filemanagement import new as new_drawing
from ezdxf.filemanagement import readfile as read_drawing
from ezdxf.lldxf.const import DXFStructureError

from mission.common.units import DRAWING_UNITS
from mission.files.rundir import RunDir, RunDirError
from mission.plan import PlanFileError, check_plan, load_plan
from mission.plan.model import Plan
from mission.plan.svg import render_svg
from vehicle.errors import ExitCode, TrackpilotError

__all__ = ["AsBuilt", "ReportError", "StationAsBuilt", "drawing_of", "read_as_built"]

LAYER = "TRACKPILOT-AS-BUILT"
BLOCK = "TP_STATION"
COLUMNS = [
    "station",
    "planned_x_m",
    "planned_y_m",
    "estimated_x_m",
    "estimated_y_m",
    "estimated_heading_deg",
    "uncertainty95_m",
    "placement_m",
    "verdict",
    "work",
    "work_time_s",
    "checks",
    "fixes",
    "true_x_m",
    "true_y_m",
    "error_m",
]


# Stations in the picture by their verdict: within green, unverified amber, outside red.
VERDICT_COLOURS = {"within": "#2e8b3e", "unverified": "#d98c00", "outside": "#c8281a"}


class ReportError(TrackpilotError):
    """The run directory cannot give a report; the message says why."""

    exit_code = ExitCode.FAILED


@dataclass
class StationAsBuilt:
    """One station: planned, estimated (and true, in simulation), and its evidence."""

    id: str
    planned: tuple[float, float] | None
    estimated: tuple[float, float, float] | None  # x, y, heading degrees
    uncertainty_m: float | None
    placement_m: float | None
    verdict: str
    work: str
    work_time_s: float | None
    true: tuple[float, float] | None = None
    error_m: float | None = None
    checks: list[str] = field(default_factory=list)  # "lobby-S, T6: 4 used"
    fixes: int = 0  # total-station fixes while it was approached and measured

    def row(self) -> list[Any]:
        def r(v: float | None, places: int = 4) -> Any:
            return "" if v is None else round(v, places)

        p, e, t = self.planned, self.estimated, self.true
        return [
            self.id,
            r(p and p[0]),
            r(p and p[1]),
            r(e and e[0]),
            r(e and e[1]),
            r(e and e[2], 3),
            r(self.uncertainty_m),
            r(self.placement_m),
            self.verdict,
            self.work,
            r(self.work_time_s, 1),
            "; ".join(self.checks),
            self.fixes,
            r(t and t[0]),
            r(t and t[1]),
            r(self.error_m),
        ]


@dataclass
class AsBuilt:
    run_dir: Path
    plan_file: Path
    plan: Plan
    completed: bool
    tolerance_m: float
    stations: list[StationAsBuilt]
    simulated: bool
    meta: dict[str, Any]

    # --- the three outputs ---------------------------------------------------------

    def csv_text(self) -> str:
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(COLUMNS)
        for s in self.stations:
            writer.writerow(s.row())
        return out.getvalue()

    def write_dxf(self, path: Path, over: Path | None = None) -> None:
        """The stations as points with attributes on their own layer, in the drawing's
        own coordinates and units (the site file's ``drawing``; metres without one),
        into a copy of ``over`` (the drawing itself) when given."""
        ref = self.plan.drawing
        scale = 1.0 if ref is None else 1.0 / ref.metres_per_unit
        if over is not None:
            try:
                doc = read_drawing(over)
            except (OSError, DXFStructureError) as exc:
                raise ReportError(f"cannot read the drawing {over}: {exc}") from None
        else:
            doc = new_drawing("R2010")
            unit = DRAWING_UNITS["m"] if ref is None else DRAWING_UNITS[ref.units]
            doc.header["$INSUNITS"] = unit.insunits
        if LAYER not in doc.layers:
            doc.layers.add(LAYER, color=1)
        if BLOCK not in doc.blocks:
            block = doc.blocks.new(BLOCK)
            block.add_point((0, 0))
            block.add_circle((0, 0), 0.05 * scale)
            for k, tag in enumerate(("ID", "VERDICT", "UNCERTAINTY_MM", "WORK", "PLANNED")):
                at = (0.08 * scale, -0.08 * scale * k)
                block.add_attdef(tag, at, dxfattribs={"height": 0.05 * scale})
        msp = doc.modelspace()
        turn = 0.0 if ref is None else ref.rotation_deg
        for s in self.stations:
            if s.estimated is None:
                continue
            x, y, heading = s.estimated
            at = (x, y) if ref is None else ref.to_drawing(x, y)
            ref_block = msp.add_blockref(
                BLOCK, at, dxfattribs={"layer": LAYER, "rotation": heading + turn}
            )
            planned = "" if s.planned is None else f"{s.planned[0]:.4f} {s.planned[1]:.4f}"
            ref_block.add_auto_attribs(
                {
                    "ID": s.id,
                    "VERDICT": s.verdict,
                    "UNCERTAINTY_MM": _mm(s.uncertainty_m),
                    "WORK": s.work,
                    "PLANNED": planned,
                }
            )
        doc.saveas(path)

    def html_text(self) -> str:
        checked = check_plan(self.plan)
        colours = {s.id: VERDICT_COLOURS.get(s.verdict, "#888888") for s in self.stations}
        picture = render_svg(
            self.plan, checked, title=f"{self.plan.name}: as built", colours=colours
        )
        rows = []
        for s in self.stations:
            cells = s.row()
            verdict = html.escape(s.verdict)
            rows.append(
                '<tr class="'
                + verdict
                + '">'
                + "".join(f"<td>{html.escape(str(c))}</td>" for c in cells)
                + "</tr>"
            )
        heads = "".join(f"<th>{html.escape(c)}</th>" for c in COLUMNS)
        state = "completed" if self.completed else "not completed"
        summary = (
            f"{len(self.stations)} stations; {sum(s.verdict == 'within' for s in self.stations)} "
            f"known within ±{self.tolerance_m * 1000:.0f} mm; run {state}"
        )
        return _PAGE.format(
            title=html.escape(f"{self.plan.name}: as built"),
            summary=html.escape(summary),
            meta=html.escape(json.dumps(self.meta, sort_keys=True)),
            picture=picture.split("?>", 1)[-1],
            heads=heads,
            rows="\n".join(rows),
        )


_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ font-family: sans-serif; margin: 1.5em; color: #222; }}
h1 {{ font-size: 1.4em; }} .meta {{ color: #666; font-size: 0.8em; }}
.picture svg {{ max-width: 100%; height: auto; border: 1px solid #ccc; }}
table {{ border-collapse: collapse; font-size: 0.85em; margin-top: 1em; }}
th, td {{ border: 1px solid #bbb; padding: 0.25em 0.5em; text-align: right; }}
th {{ background: #eee; }} td:first-child {{ text-align: left; font-weight: bold; }}
tr.within td {{ background: #dff3df; }} tr.outside td {{ background: #f8d4d0; }}
tr.unverified td {{ background: #fbefc8; }}
</style></head>
<body>
<h1>{title}</h1>
<p>{summary}</p>
<div class="picture">{picture}</div>
<table><thead><tr>{heads}</tr></thead>
<tbody>
{rows}
</tbody></table>
<p class="meta">{meta}</p>
</body></html>
"""


def _mm(value: float | None) -> str:
    return "" if value is None else f"{value * 1000:.1f}"


def _evidence(log: list[dict[str, Any]]) -> dict[str, tuple[list[str], int]]:
    """Per station: the checks since the previous station, and the total station's
    fixes from the previous station's end until its own work started."""
    out: dict[str, tuple[list[str], int]] = {}
    checks: list[str] = []
    fixes_seen = 0
    fixes_at_last = 0
    for record in log:
        event = record.get("event")
        if event == "ts_fixes":
            fixes_seen = int(record.get("fixes", fixes_seen))
        elif event == "check":
            names = ", ".join(str(n) for n in record.get("landmarks") or ())
            checks.append(f"{names}: {record.get('used', 0)} used")
        elif event == "work_start":
            station = str(record.get("station"))
            out[station] = (checks, fixes_seen - fixes_at_last)
            checks = []
        elif event in ("work_done", "work_failed"):
            fixes_at_last = fixes_seen  # the next station's evidence starts as it leaves
    return out


def read_as_built(run_dir: Path, plan_file: Path | None = None) -> AsBuilt:
    """The as-built of the run in ``run_dir`` (its plan from run.json unless given)."""
    if not run_dir.is_dir():
        raise ReportError(f"{run_dir} is not a directory: give a run directory (runs/...)")
    run = RunDir(run_dir)
    try:
        meta = run.read_meta()
        report = run.read_report()
        log = run.events()
    except RunDirError as exc:
        raise ReportError(str(exc)) from None
    path = plan_file or Path(meta.plan_file)
    try:
        loaded = load_plan(path)
    except PlanFileError as exc:
        raise ReportError(f"the run's plan: {exc} (give it with --plan)") from None
    if loaded.plan is None:
        raise ReportError(f"the run's plan {path} does not load: `trackpilot validate {path}`")
    evidence = _evidence(log)
    stations = []
    for s in report.stations:
        checks, fixes = evidence.get(s.id, ([], 0))
        stations.append(
            StationAsBuilt(
                s.id,
                s.planned,
                s.estimated,
                s.uncertainty_m,
                s.estimated_placement_m,
                "-" if s.verdict is None else s.verdict.value,
                s.work,
                s.time_s,
                None if s.measured is None else (s.measured[0], s.measured[1]),
                s.error_m,
                checks,
                fixes,
            )
        )
    return AsBuilt(
        run_dir,
        path,
        loaded.plan,
        report.completed,
        loaded.plan.tolerance_m,
        stations,
        any(s.true is not None for s in stations),
        meta.to_json(),
    )


def drawing_of(plan_file: Path, plan: Plan) -> tuple[Path | None, str]:
    """The drawing the plan was imported from, when it is beside the plan and unchanged
    since (its SHA-256 as the site file records it); else None and why not."""
    ref = plan.drawing
    if ref is None:
        return None, "the plan names no drawing (it was not imported)"
    candidate = plan_file.parent / ref.file
    if not candidate.is_file():
        return None, f"its drawing {ref.file} is not beside the plan"
    if hashlib.sha256(candidate.read_bytes()).hexdigest() != ref.sha256:
        return None, f"{ref.file} has changed since the plan was imported from it"
    return candidate, ""
