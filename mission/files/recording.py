"""Recordings of runs: rerun ``.rrd`` files that open ready to read (docs/recording.md).

The recorder only observes: the executor's link calls it each control step with the
status, and the run calls it with events and station results. Each concern has its
own ``log_*`` function; the entity paths form one tree; the scenery is logged once,
as static; the viewer layout (blueprint) is built in one place.

Speed: one rerun ``log`` call per signal per step would cost far more than the
simulated step itself, so per-step values are buffered and sent as columns
(``send_columns``) every few thousand steps.

Reproducibility: the recording id is derived from the plan's hash and the seed, the
wall-clock timelines are off, no recording properties (with their start time) are
sent, and the blueprint's views and containers have ids derived from their place in
it, so the same plan and seed record the same content: every entity, component,
timeline and value (docs/recording.md). The bytes of the file are rerun's own (its
row ids and some orderings differ from process to process) and are not promised.
"""

from __future__ import annotations

import math
import threading
import uuid
from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import shapely

from mission.files.rundir import RecordingError, free_bytes
from mission.links.vehicle_link import StepSample, VehicleLink
from mission.plan.check import CheckResult, ThingKind
from mission.plan.geometry import footprints
from mission.plan.model import Plan

__all__ = ["ENTITY_PATHS", "Recorder", "blueprint", "open_recorder"]

APPLICATION_ID = "trackpilot"
FLUSH_EVERY = 4096  # steps buffered before a send_columns
FLUSH_TIMEOUT_S = 60.0  # a healthy file sink drains in well under a second
SAVE_TIMEOUT_S = 30.0  # and starts in milliseconds
MIN_FREE_TO_RECORD_BYTES = 64_000_000  # a long mission's recording is some tens of MB
_ABANDONED: list[rr.RecordingStream] = []
FOOTPRINT_EVERY = 10  # steps between footprints (shown only at the cursor)
SIGNALS = (
    ("signals/tracks/left/order", "left_order"),
    ("signals/tracks/left/measured", "left_speed"),
    ("signals/tracks/right/order", "right_order"),
    ("signals/tracks/right/measured", "right_speed"),
    ("signals/valves/left", "left_volts"),
    ("signals/valves/right", "right_volts"),
    ("signals/heading/estimated", "heading_est"),
    ("signals/heading/true", "heading_true"),
    ("signals/gyro/rate", "gyro_rate"),
    ("signals/gyro/bias", "gyro_bias"),
    ("signals/uncertainty", "uncertainty"),
)

#: The entity paths a recording holds (documented in docs/recording.md).
ENTITY_PATHS = {
    "site": "the site frame (y up: a Transform3D with scale [1, -1, 1] for rerun's y-down 2D)",
    "site/plan/boundary": "the free floor's outline",
    "site/plan/walls": "interior walls, drawn at their thickness",
    "site/plan/obstacles": "obstacles, labelled",
    "site/plan/zones": "keep-out (red), slow (amber) and no-legs (blue) zones, labelled",
    "site/plan/route": "the planned route's centre path",
    "site/plan/swept": "the outline of the footprint swept along the route",
    "site/plan/stations": "the stations where the plan puts them, labelled",
    "site/vehicle/estimated": "the estimated position, one point per control step",
    "site/vehicle/measured": "the measured (simulated: true) position, one point per step",
    "site/vehicle/footprint": "the vehicle's footprint at the estimated pose",
    "site/prediction": "with run --predict N: each station's predicted 95 % error ellipse",
    "site/stations": "each station at its measured position, coloured by its error against "
    "the tolerance, with the error vector to the estimate (site/stations/<id>)",
    "signals/tracks/left/order": "left track speed order, m/s",
    "signals/tracks/left/measured": "left track measured speed, m/s",
    "signals/tracks/right/order": "right track speed order, m/s",
    "signals/tracks/right/measured": "right track measured speed, m/s",
    "signals/valves/left": "left valve, V",
    "signals/valves/right": "right valve, V",
    "signals/heading/estimated": "heading estimate, degrees",
    "signals/heading/true": "true (simulated) heading, degrees",
    "signals/gyro/rate": "drift-compensated gyro rate, °/s",
    "signals/gyro/bias": "gyro bias estimate, °/s",
    "signals/uncertainty": "the estimate's 95 % position radius (from its covariance), m",
    "events": "commands, legs, robot work, e-stops, faults (text log)",
}

_GREY = (120, 120, 120)
_WALL = (70, 70, 70)
_PREDICTED = (150, 60, 200)  # predicted 95 % error ellipses
_OBSTACLE = (140, 100, 40)
_ZONE = {"keep-out": (224, 48, 30), "slow": (224, 168, 0), "no-legs": (47, 111, 208)}
_ROUTE = (30, 95, 170)
_SWEPT = (120, 170, 220)
_EST = (30, 95, 230)
_TRUE = (230, 110, 20)
_OK = (40, 150, 60)
_BAD = (215, 40, 30)


def blueprint() -> rrb.Blueprint:
    """The viewer layout: the site on the left, the signals and the events on the right."""
    trail = rrb.VisibleTimeRange(
        "vehicle_time",
        start=rrb.TimeRangeBoundary.infinite(),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )
    now = rrb.VisibleTimeRange(
        "vehicle_time",
        start=rrb.TimeRangeBoundary.cursor_relative(),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )
    # The view's space is the root: the flip of "site" (y up) applies only to children of
    # the view's origin, so the origin must be above it.
    site = rrb.Spatial2DView(
        origin="/",
        contents="site/**",
        name="Site",
        time_ranges=[trail],
        overrides={"site/vehicle/footprint": [rrb.VisibleTimeRanges([now])]},
    )
    signals = rrb.Vertical(
        rrb.TimeSeriesView(origin="signals/tracks", name="Track speeds: order and measured (m/s)"),
        rrb.TimeSeriesView(origin="signals/valves", name="Valves (V)"),
        rrb.TimeSeriesView(origin="signals/heading", name="Heading: estimate and truth (°)"),
        rrb.TimeSeriesView(origin="signals/gyro", name="Gyro rate and bias (°/s)"),
        rrb.TimeSeriesView(origin="signals/uncertainty", name="Estimate's 95 % radius (m)"),
    )
    layout = rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(site, rrb.TextLogView(origin="events", name="Events"), row_shares=[3, 1]),
            signals,
            column_shares=[3, 2],
        ),
        # Follow the latest data: a finished run opens at its end, with every trail.
        rrb.TimePanel(timeline="vehicle_time", play_state="following", state="collapsed"),
        collapse_panels=True,
    )
    _number_blueprint(layout)
    return layout


def _number_blueprint(layout: rrb.Blueprint) -> None:
    """Ids derived from each view's and container's place in the layout, in place of
    rerun's random ones, so that the blueprint is the same in every recording."""

    def visit(part: Any, place: str) -> None:
        part.id = uuid.uuid5(uuid.NAMESPACE_URL, f"trackpilot:blueprint/{place}")
        for k, child in enumerate(getattr(part, "contents", None) or []):
            if hasattr(child, "id"):
                visit(child, f"{place}/{k}")

    visit(layout.root_container, "root")


class Recorder:
    """Writes one run's recording."""

    def __init__(
        self,
        path: Path | None,
        *,
        run_key: str,
        plan: Plan,
        checked: CheckResult,
        memory: bool = False,
    ) -> None:
        """``run_key`` (plan hash and seed) fixes the recording id; ``memory`` is for tests."""
        self.path = path
        self._plan = plan
        recording_id = str(uuid.uuid5(uuid.NAMESPACE_URL, f"trackpilot:{run_key}"))
        self.rec = rr.RecordingStream(
            APPLICATION_ID,
            recording_id=recording_id,
            send_properties=False,
            # A chunk per log call: rerun's default batcher cuts by wall-clock time.
            # (The per-step values come in large send_columns chunks anyway.)
            batcher_config=rr.ChunkBatcherConfig(
                flush_num_rows=1, flush_num_bytes=1, flush_tick=timedelta(days=1)
            ),
        )
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        self._memory = self.rec.memory_recording() if memory else None
        if path is not None and not memory:
            self._save(path)
        elif memory:
            self.rec.send_blueprint(blueprint())
        self._live: list[Any] = []  # live sinks besides the file
        self._rows: list[StepSample] = []
        self._steps = 0
        self._events = 0
        self._last_time = -1.0
        self.log_site(checked)

    def _save(self, path: Path) -> None:
        """Start the file sink; :class:`RecordingError` when the disk has no room for
        a recording or the sink cannot start (the SDK may block for good on a disk
        that fills as it opens the file, so it gets a bounded time)."""
        free = free_bytes(path.parent)
        if free is not None and free < MIN_FREE_TO_RECORD_BYTES:
            raise RecordingError(
                f"{path.name}: only {free / 1e6:.0f} MB free on its disk, not recording"
            )
        started = threading.Event()
        failed: list[BaseException] = []

        def save() -> None:
            try:
                self.rec.save(path, default_blueprint=blueprint())
            except Exception as exc:  # the SDK's error type is not part of its API
                failed.append(exc)
            finally:
                started.set()

        threading.Thread(target=save, name="recording-save", daemon=True).start()
        if not started.wait(SAVE_TIMEOUT_S):
            # Never dropped, and no flush at exit: either would wait on the stuck sink.
            _ABANDONED.append(self.rec)
            rr.unregister_shutdown()
            raise RecordingError(f"{path.name}: the file sink did not start (a full disk?)")
        if failed:
            raise RecordingError(f"{path.name}: cannot be written ({failed[0]})")

    # --- live viewing -------------------------------------------------------------

    def serve_live(self, port: int = 9876) -> str:
        """Also stream to a gRPC server on loopback; the address a viewer connects to."""
        server = rr.GrpcServerSink(bind_ip="127.0.0.1", port=port)
        self._also(server)
        return str(server.uri)

    def view_live(self, port: int = 9876) -> None:
        """Spawn a viewer (it needs a display) and stream to it as well as to the file."""
        self.rec.spawn(port=port, connect=False)
        self._also(rr.GrpcSink(f"rerun+http://127.0.0.1:{port}/proxy"))

    def _also(self, sink: Any) -> None:
        """Send to ``sink`` besides the file. Setting sinks starts them afresh (the file
        too), so this is done before the run's first step, and the scenery goes again."""
        self._live.append(sink)
        sinks: list[Any] = list(self._live)
        if self.path is not None:
            sinks.insert(0, rr.FileSink(str(self.path)))
        self.rec.set_sinks(*sinks, default_blueprint=blueprint())
        self.log_site(self._checked)

    # --- scenery -----------------------------------------------------------------

    def log_prediction(self, ellipses: dict[str, tuple[float, float, float, float, float]]) -> None:
        """Each station's predicted 95 % error ellipse (``trackpilot predict``), static:
        centre x, y; semi-axes a, b (m); the major axis's angle (degrees)."""
        t = np.linspace(0.0, 2 * np.pi, 49)
        strips = []
        for cx, cy, a, b, angle in ellipses.values():
            c, s = math.cos(math.radians(angle)), math.sin(math.radians(angle))
            x, y = a * np.cos(t), b * np.sin(t)
            strips.append(np.column_stack([cx + c * x - s * y, cy + s * x + c * y]))
        if strips:
            self.rec.log(
                "site/prediction",
                rr.LineStrips2D(strips, colors=[_PREDICTED], radii=[0.015], labels=list(ellipses)),
                static=True,
            )

    def log_site(self, checked: CheckResult) -> None:
        """The plan, logged once as static: boundary, walls, obstacles, route, swept area."""
        self._checked = checked
        rec, plan = self.rec, self._plan
        rec.log("site", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
        boundary = [*plan.site.boundary, plan.site.boundary[0]]
        rec.log(
            "site/plan/boundary",
            rr.LineStrips2D([boundary], colors=[_GREY], radii=[0.03]),
            static=True,
        )
        walls = [t for t in checked.things if t.kind is ThingKind.WALL]
        obstacles = [t for t in checked.things if t.kind is ThingKind.OBSTACLE]
        if walls:
            rec.log(
                "site/plan/walls",
                rr.LineStrips2D(
                    [list(w.geometry.exterior.coords) for w in walls], colors=[_WALL], radii=[0.03]
                ),
                static=True,
            )
        if obstacles:
            rec.log(
                "site/plan/obstacles",
                rr.LineStrips2D(
                    [list(o.geometry.exterior.coords) for o in obstacles],
                    colors=[_OBSTACLE],
                    radii=[0.03],
                    labels=[o.name.removeprefix("obstacle ").strip("'") for o in obstacles],
                ),
                static=True,
            )
        zones = [z for z in plan.site.zones if len(set(z.polygon)) >= 3]
        if zones:
            rec.log(
                "site/plan/zones",
                rr.LineStrips2D(
                    [[*z.polygon, z.polygon[0]] for z in zones],
                    colors=[_ZONE.get(z.kind, _GREY) for z in zones],
                    radii=[0.03],
                    labels=[f"{z.name} ({z.kind})" for z in zones],
                ),
                static=True,
            )
        paths = [g.path.tolist() for g in checked.items if len(g.path) >= 2]
        if paths:
            rec.log(
                "site/plan/route",
                rr.LineStrips2D(paths, colors=[_ROUTE], radii=[0.02]),
                static=True,
            )
        hulls = [h for g in checked.items for h in g.hulls]
        if hulls:
            swept = shapely.union_all(hulls)
            rings = [list(p.exterior.coords) for p in getattr(swept, "geoms", [swept])]
            rec.log(
                "site/plan/swept",
                rr.LineStrips2D(rings, colors=[_SWEPT], radii=[0.015]),
                static=True,
            )
        # Styles of the per-step entities, once, as static: the columns carry positions only.
        for path, colour in (("site/vehicle/estimated", _EST), ("site/vehicle/measured", _TRUE)):
            rec.log(path, rr.Points2D.from_fields(colors=[colour], radii=[0.03]), static=True)
        rec.log(
            "site/vehicle/footprint",
            rr.LineStrips2D.from_fields(colors=[_EST], radii=[0.02]),
            static=True,
        )
        stations = [(g.item.id, g.after) for g in checked.items if hasattr(g.item, "id")]
        if stations:
            rec.log(
                "site/plan/stations",
                rr.Points2D(
                    [[p.x_m, p.y_m] for _, p in stations],
                    labels=[s for s, _ in stations],
                    colors=[_GREY],
                    radii=[0.08],
                ),
                static=True,
            )

    # --- per step ------------------------------------------------------------------

    def log_sample(self, sample: StepSample) -> None:
        """The hot path: one step, buffered and sent as columns."""
        if sample.time_s <= self._last_time:
            return  # a status seen twice (the link repeats its last one)
        self._last_time = sample.time_s
        self._rows.append(sample)
        if len(self._rows) >= FLUSH_EVERY:
            self.flush_steps()

    def flush_steps(self) -> None:
        """Send the buffered steps as columns."""
        if not self._rows:
            return
        a = np.asarray(self._rows, dtype=float)
        self._rows = []
        n = len(a)
        time = a[:, 0]
        steps = np.arange(self._steps, self._steps + n)
        self._steps += n
        # The paths carry both timelines; the signals only the vehicle's time (the index
        # columns are repeated per entity and would otherwise dominate the file).
        both = [rr.TimeColumn("vehicle_time", duration=time), rr.TimeColumn("step", sequence=steps)]
        timed = [rr.TimeColumn("vehicle_time", duration=time)]
        send = self.rec.send_columns
        send("site/vehicle/estimated", both, rr.Points2D.columns(positions=a[:, 1:3]))
        has_truth = bool(np.isfinite(a[:, 4:6]).all())
        if has_truth:
            send("site/vehicle/measured", both, rr.Points2D.columns(positions=a[:, 4:6]))
        # The footprint is only shown at the cursor: every tenth step (0.5 s) is enough.
        pick = np.flatnonzero(steps % FOOTPRINT_EVERY == 0)
        if pick.size:
            corners = footprints(
                a[pick][:, 1:4], self._plan.vehicle.length_m, self._plan.vehicle.width_m
            )
            closed = np.concatenate([corners, corners[:, :1]], axis=1)
            send(
                "site/vehicle/footprint",
                [rr.TimeColumn("vehicle_time", duration=time[pick])],
                rr.LineStrips2D.columns(strips=list(closed)),
            )
        degrees = np.degrees
        values = {
            "left_order": a[:, 7],
            "right_order": a[:, 8],
            "left_speed": a[:, 9],
            "right_speed": a[:, 10],
            "left_volts": a[:, 11],
            "right_volts": a[:, 12],
            "heading_est": degrees(a[:, 3]),
            "heading_true": degrees(a[:, 6]),
            "gyro_rate": degrees(a[:, 13]),
            "gyro_bias": degrees(a[:, 14]),
            "uncertainty": a[:, 15],
        }
        for path, key in SIGNALS:
            if key == "heading_true" and not has_truth:
                continue
            send(path, timed, rr.Scalars.columns(scalars=values[key]))

    # --- events and stations -----------------------------------------------------------

    def log_record(self, record: dict[str, Any]) -> None:
        """One of the run log's records as an event, with its level."""
        self.log_event(float(record["t"]), _event_text(record), _event_level(record))

    def log_event(self, time_s: float, text: str, level: str = "INFO") -> None:
        """A line in the event log at ``time_s``."""
        # No flush of the buffered steps first: rerun orders by the timelines, not by the
        # file, and early flushes would cut the columns into many small chunks.
        self.rec.set_time("vehicle_time", duration=time_s)
        self.rec.set_time("step", sequence=self._steps + len(self._rows))
        # Numbered, so that a reader finds an event lost to damage (replay --summary).
        self.rec.log("events", rr.TextLog(text, level=level), rr.AnyValues(event_seq=self._events))
        self._events += 1

    def log_station(
        self,
        time_s: float,
        station_id: str,
        estimated: tuple[float, float, float] | None,
        measured: tuple[float, float, float] | None,
        tolerance_m: float,
    ) -> None:
        """A station at its measured position, coloured by its error, with the error vector."""
        if estimated is None:
            return
        self.rec.set_time("vehicle_time", duration=time_s)
        self.rec.set_time("step", sequence=self._steps + len(self._rows))
        at = measured or estimated
        error = (
            None
            if measured is None
            else math.hypot(estimated[0] - measured[0], estimated[1] - measured[1])
        )
        colour = _GREY if error is None else (_OK if error <= tolerance_m else _BAD)
        label = station_id if error is None else f"{station_id} {error * 1000:.0f} mm"
        path = f"site/stations/{rr.escape_entity_path_part(station_id)}"
        self.rec.log(
            path,
            rr.Points2D([[at[0], at[1]]], labels=[label], colors=[colour], radii=[0.12]),
            rr.AnyValues(
                error_m=math.nan if error is None else error,
                tolerance_m=tolerance_m,
                station_id=station_id,
            ),
        )
        self.rec.log(
            f"{path}/error",
            rr.Arrows2D(
                origins=[[at[0], at[1]]],
                vectors=[[estimated[0] - at[0], estimated[1] - at[1]]],
                colors=[colour],
                radii=[0.02],
            ),
        )

    def close(self) -> bytes | None:
        """Flush everything and finish the file; the bytes of an in-memory recording.
        :class:`RecordingError` when the file could not be finished (a full disk)."""
        self.flush_steps()
        try:
            # A sink that failed (no room) never drains: wait a bounded time for it.
            self.rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except Exception as exc:  # the SDK's error type is not part of its API
            self.rec.flush(timeout_sec=0.0)
            raise RecordingError(f"the recording could not be finished ({exc})") from None
        if self._memory is not None:
            return self._memory.drain_as_bytes()
        self.rec.disconnect()  # finishes the file sink (its footer)
        free = None if self.path is None else free_bytes(self.path.parent)
        if self.path is not None and free is not None and free < 1_000_000:
            raise RecordingError(
                f"{self.path.name}: the disk is full, the recording may be cut short"
            )
        return None


def _event_text(record: dict[str, Any]) -> str:
    details = ", ".join(f"{k}={v}" for k, v in record.items() if k not in ("t", "event"))
    return f"{record['event']}: {details}" if details else str(record["event"])


def _event_level(record: dict[str, Any]) -> str:
    event = str(record["event"])
    if event in ("mission_stopped", "work_failed"):
        return "ERROR"
    if record.get("outcome") not in (None, "done"):
        return "WARN"
    return "INFO"


def open_recorder(
    path: Path,
    *,
    run_key: str,
    plan: Plan,
    checked: CheckResult,
    link: VehicleLink,
    view: bool = False,
    serve: bool = False,
) -> tuple[Recorder, str | None]:
    """The run's recording, fed every step's sample by the link; with ``view`` streamed
    to a spawned viewer too, with ``serve`` served on loopback (its address returned)."""
    recorder = Recorder(path, run_key=run_key, plan=plan, checked=checked)
    if view:
        recorder.view_live()
    address = recorder.serve_live() if serve else None
    link.observe(recorder.log_sample)
    return recorder, address
