"""The total station over GeoCOM: the real driver (geocompy) against the simulated instrument.

In process the instrument sees the simulated vehicle's truth and keeps its clock; the
driver, the feed and the filter are the ones a run uses. One test goes through a TCP
port with geocompy's own socket connection.
"""

import math
import time
from collections import deque
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from geocompy.communication import open_socket
from hypothesis import given, settings
from hypothesis import strategies as st

from mission.execution.session import MissionRun, carry_out
from mission.execution.vehicles import open_simulated
from mission.files.records import RunMeta, StopCause
from mission.files.rundir import RunDir, plan_hash, read_log
from mission.instruments.feed import FixFeed, InstrumentRig
from mission.instruments.setup import load_instrument_config, parse_instrument_config
from mission.instruments.total_station import (
    ClockOffset,
    ControlPoint,
    GeoComTotalStation,
    LockState,
    SiteFrame,
    TotalStationError,
    parse_instrument_address,
    resection,
)
from mission.plan import check_plan, compile_plan, load_plan
from tests.mission.geocom_helpers import _no_geocom_wait, instrument, station
from vehicle.sim.geocom import InstrumentServer, instrument_angles
from vehicle.status import State

__all__ = ["_no_geocom_wait"]

ROOT = Path(__file__).parents[3]
CONFIG = load_instrument_config(ROOT / "config" / "total-station-sim.yaml")
SETUP, SIMULATED = CONFIG.setup, CONFIG.simulated
assert SETUP is not None and SIMULATED is not None
SMALL = ROOT / "tests" / "plans" / "small-room.yaml"


class World:
    """A clock and a prism for the instrument: the truth at any time, as a table."""

    def __init__(self, start=(2.0, 7.5)):
        self.t = 0.0
        self.at = start
        self.speed = (0.0, 0.0)

    def clock(self):
        return self.t

    def prism(self, t_s):
        return (t_s, self.at[0] + self.speed[0] * t_s, self.at[1] + self.speed[1] * t_s)


def opened(params=SIMULATED, setup=SETUP, world=None, seed=1):
    world = world or World()
    sim = instrument(params, world.clock, world.prism, seed)
    ts, conn = station(sim, setup, world.clock)
    return ts, conn, world


def test_a_resection_reports_each_control_point_and_finds_the_set_up():
    ts, _, world = opened()
    report = ts.set_up(*world.at)
    assert [r.name for r in report.residuals] == ["CP1", "CP2", "CP3"]
    assert all(r.residual_m < 0.002 for r in report.residuals)
    f = report.frame
    assert math.hypot(f.x_m - SIMULATED.x_m, f.y_m - SIMULATED.y_m) < 0.002
    assert abs(f.orientation_rad - SIMULATED.orientation_rad) < math.radians(0.02)
    assert "CP3: residual" in "\n".join(report.lines())


def test_a_control_point_off_its_survey_refuses_the_set_up_and_names_it():
    # The survey has CP2 30 mm from where its prism stands.
    moved = tuple(
        ControlPoint(p.name, p.x_m + (0.03 if p.name == "CP2" else 0.0), p.y_m)
        for p in SETUP.control_points
    )
    ts, _, world = opened(setup=replace(SETUP, control_points=moved))
    with pytest.raises(TotalStationError, match=r"control point CP2 is \d+\.\d mm off"):
        ts.set_up(*world.at)


def test_a_given_set_up_is_checked_on_the_control_points():
    exact = SiteFrame(SIMULATED.x_m, SIMULATED.y_m, SIMULATED.orientation_rad)
    ts, _, world = opened(setup=replace(SETUP, method="given", frame=exact))
    report = ts.set_up(*world.at)
    assert report.method == "given" and report.frame == exact
    assert all(r.residual_m < 0.003 for r in report.residuals)
    wrong = SiteFrame(SIMULATED.x_m + 0.05, SIMULATED.y_m, SIMULATED.orientation_rad)
    ts, _, world = opened(setup=replace(SETUP, method="given", frame=wrong))
    with pytest.raises(TotalStationError, match="mm off after the set-up"):
        ts.set_up(*world.at)


def test_no_prism_where_a_control_point_should_be_is_a_clear_error():
    rough = replace(SETUP, frame=SiteFrame(0.5, 0.5, math.radians(40)))  # 40° off
    ts, _, world = opened(setup=rough)
    with pytest.raises(TotalStationError, match="no prism found at control point CP1"):
        ts.set_up(*world.at)


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-50, 50),
    y=st.floats(-50, 50),
    theta=st.floats(-math.pi, math.pi),
    points=st.lists(
        st.tuples(st.floats(-30, 30), st.floats(-30, 30)), min_size=2, max_size=6, unique=True
    ),
)
def test_a_resection_of_exact_measurements_is_the_set_up(x, y, theta, points):
    spread = max(math.dist(a, b) for a in points for b in points)
    if spread < 1.0:
        return
    c, s = math.cos(theta), math.sin(theta)
    observed = []
    for i, (px, py) in enumerate(points):
        dx, dy = px - x, py - y
        observed.append((ControlPoint(f"P{i}", px, py), c * dx + s * dy, -s * dx + c * dy))
    found = resection(observed)
    assert math.hypot(found.x_m - x, found.y_m - y) < 1e-6
    assert abs(math.remainder(found.orientation_rad - theta, 2 * math.pi)) < 1e-9
    for p, e, n in observed:
        assert math.dist(found.to_site(e, n), (p.x_m, p.y_m)) < 1e-6
        assert abs(math.remainder(found.hz_to(p.x_m, p.y_m) - math.atan2(e, n), 2 * math.pi)) < 1e-9


def test_each_fix_carries_the_instruments_time_mapped_to_the_hosts():
    lagged = replace(SIMULATED, edm_lag_s=0.2, edm_period_s=0.05)
    ts, _, world = opened(params=lagged)
    ts.set_up(*world.at)
    world.speed = (0.07, 0.0)
    for k in range(1, 20):
        world.t = 10.0 + 0.1 * k
        poll = ts.poll()
        assert poll.lock is LockState.LOCKED and poll.fix is not None
        # The coordinate is 0.2-0.25 s old; the instrument's clock (1234.567 s at the
        # host's zero) is found from the round trips.
        assert 0.2 - 1e-6 <= world.t - poll.fix.host_s <= 0.25 + 1e-6
        x_then = world.prism(poll.fix.host_s)[1]
        assert abs(poll.fix.x_m - x_then) < 0.006
    assert ts.offset_s == pytest.approx(SIMULATED.power_on_s, abs=1e-6)


def test_the_clock_offset_takes_the_shortest_round_trip():
    clocks = ClockOffset(window=8)
    clocks.add(0.0, 0.2, 100.05)  # slow: the answer sat in a queue
    clocks.add(1.0, 1.01, 101.005)
    clocks.add(2.0, 2.3, 102.2)
    assert clocks.offset_s == pytest.approx(100.0)
    assert clocks.bound_s == pytest.approx(0.005)


def test_error_codes_busy_silent_and_garbled_are_no_fix_and_say_why():
    ts, conn, world = opened(params=replace(SIMULATED, busy_every=3))
    ts.set_up(*world.at)
    answers = [ts.poll() for _ in range(6)]
    busy = [a for a in answers if a.fix is None]
    assert len(busy) == 2
    assert all(a.lock is LockState.LOCKED and a.detail == "TMC_BUSY" for a in busy)
    conn.silent = True
    poll = ts.poll()
    assert poll.lock is LockState.SILENT and poll.fix is None and poll.detail == "COM_TIMEDOUT"
    conn.silent, conn.garble = False, True
    poll = ts.poll()
    assert poll.lock is LockState.SILENT and poll.detail == "COM_TR_ID_MISMATCH"
    conn.garble = False
    assert ts.poll().fix is not None


def test_lost_lock_is_no_fix_until_the_prism_is_in_sight_and_locked_again():
    hidden = replace(SIMULATED, lost_lock=((5.0, 10.0),))
    ts, _, world = opened(params=hidden)
    ts.set_up(*world.at)
    world.t = 6.0
    poll = ts.poll()
    assert poll.lock is LockState.LOST and poll.detail == "TMC_DIST_ERROR"
    world.t = 14.0
    assert ts.relock(*world.at) is not None  # still hidden
    world.t = 15.5
    assert ts.poll().lock is LockState.LOST  # in sight again, but not locked by itself
    assert ts.relock(*world.at) is None
    assert ts.poll().fix is not None


def test_an_instrument_that_does_not_answer_geocom_is_refused():
    _, conn, world = opened()
    conn.silent = True
    with pytest.raises(TotalStationError, match="does not answer GeoCOM"):
        GeoComTotalStation(conn, SETUP, world.clock)


def test_the_driver_over_a_tcp_port_with_geocompys_socket():
    world = World()
    server = InstrumentServer(
        lambda: instrument(SIMULATED, world.clock, world.prism), "127.0.0.1", 0, baud=115200
    )
    server.start()
    try:
        conn = open_socket("127.0.0.1", server.port, "tcp", timeout=5)
        # The host's own clock here: the round trips are real ones.
        ts = GeoComTotalStation(conn, SETUP, time.monotonic)
        assert ts.instrument == "TS16-SIM"
        report = ts.set_up(*world.at)
        assert all(r.residual_m < 0.002 for r in report.residuals)
        poll = ts.poll()
        assert poll.fix is not None and math.dist((poll.fix.x_m, poll.fix.y_m), world.at) < 0.005
        # 115200 baud: about 110 characters there and back take 10 ms.
        assert poll.fix.round_trip_s >= 0.007
        ts.close()
    finally:
        server.close()
    assert server.served > 10


def test_instrument_addresses_are_parsed_or_refused():
    assert parse_instrument_address("geocom://10.0.0.5:1212") == ("tcp", "10.0.0.5", 1212)
    assert parse_instrument_address("serial:///dev/ttyUSB0?baud=115200") == (
        "serial",
        "/dev/ttyUSB0",
        115200,
    )
    for bad, says in [
        ("geocom://host", "geocom://HOST:PORT"),
        ("serial:///dev/ttyUSB0?baud=1234", "baud must be one of"),
        ("http://x:1", "not an instrument address"),
    ]:
        with pytest.raises(ValueError, match=says):
            parse_instrument_address(bad)


@pytest.mark.parametrize(
    "text, where, says",
    [
        ("total-station: 2\nsetup: {}", "1:16", "total-station 2 is not a format"),
        (
            "total-station: 1\nsetup:\n  method: resection\n  at: [0, 0]\n  orientation: 0\n"
            "  control-points:\n    - {name: CP1, at: [1, 2]}\n",
            "7:5",
            "a resection needs two control points",
        ),
        (
            "total-station: 1\nsetup:\n  method: guess\n  at: [0, 0]\n  orientation: 0\n",
            "3:11",
            "must be one of resection, given",
        ),
        (
            "total-station: 1\nsetup:\n  method: given\n  at: [0, 0]\n  orientation: 0\n"
            "  sigma: -1\n",
            "6:10",
            "sigma must be at least",
        ),
        (
            "total-station: 1\nsetup:\n  method: given\n  at: [0, 0]\n  orientaton: 0\n",
            "5:3",
            "orientation",
        ),
    ],
)
def test_bad_set_up_files_are_errors_at_their_line(text, where, says):
    loaded = parse_instrument_config(text)
    assert loaded.setup is None
    found = [f for f in loaded.findings if f.severity == "error"]
    assert any(f"{f.line}:{f.column}" == where and says in f.message for f in found), found


# --- whole runs: the executor, the feed and the filter ---------------------------------


def mission(tmp_path, path, params=SIMULATED, setup=SETUP, seed=1, lag_s=0.0):
    """A run of ``path`` on the in-process simulated vehicle, tracked over GeoCOM;
    the instrument sees the truth ``lag_s`` late (a slow telemetry, a slow line)."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    plan = load_plan(path).plan
    checked = check_plan(plan)
    steps = compile_plan(plan, checked.items)
    link = open_simulated(plan, seed, None, controller="improved")
    truth = deque(maxlen=400)
    link.observers.append(
        lambda t, _s: truth.append((t, link.vehicle.truth.x_m, link.vehicle.truth.y_m))
    )

    def prism(t_s):
        t_s = min(t_s, link.time_s - lag_s)
        return next(((t, x, y) for t, x, y in reversed(truth) if t <= t_s), None)

    link.wait(3.0)
    sim = instrument(params, lambda: link.time_s, prism, seed)
    ts, _ = station(sim, setup, lambda: link.time_s)
    report = ts.set_up(plan.start.pose.x_m, plan.start.pose.y_m)
    meta = RunMeta(str(path), plan_hash(path), seed, "sim", controller="improved")
    worst = [0.0]

    def watch(t, status):
        tr = link.vehicle.truth
        worst[0] = max(worst[0], math.hypot(status.pose.x_m - tr.x_m, status.pose.y_m - tr.y_m))

    link.observers.append(watch)
    run = MissionRun(
        plan=plan,
        checked=checked,
        steps=steps,
        run_dir=RunDir(tmp_path),
        meta=meta,
        checkpoint=None,
        link=link,
        record=False,
        instrument=InstrumentRig(ts, report, setup.poll_hz, lambda: link.time_s),
    )
    report = carry_out(run, should_stop=lambda: False)
    return report, worst[0], list(read_log(tmp_path / "run.jsonl"))


def test_a_mission_tracked_over_geocom_knows_every_station_to_millimetres(tmp_path):
    report, worst, log = mission(tmp_path, ROOT / "plans" / "tight-room-door.yaml")
    assert report.completed, report.reason
    assert all(s.error_m is not None and s.error_m < 0.005 for s in report.stations)
    assert worst < 0.03
    events = [r["event"] for r in log]
    assert events[0] == "ts_setup" and "ts_closed" in events
    clocks = next(r for r in log if r["event"] == "ts_fixes")
    assert {"instrument_ms", "host_s", "vehicle_s", "age_s", "offset_s"} <= clocks.keys()


def test_late_fixes_are_applied_at_their_time(tmp_path, monkeypatch):
    # The instrument's coordinates are 1.5 s old: applied at their time the estimate
    # follows the truth while the vehicle moves; taken as new, it lags behind.
    _, worst, _ = mission(tmp_path / "a", SMALL, lag_s=1.5)
    monkeypatch.setattr("mission.instruments.feed.FixFeed._age", staticmethod(lambda fix, now: 0.0))
    _, naive, _ = mission(tmp_path / "b", SMALL, lag_s=1.5)
    assert worst < 0.03 < 0.06 < naive


def test_ten_seconds_of_lost_lock_mid_leg_coast_and_re_lock(tmp_path):
    # The tight room's first leg runs from about 60 s to 240 s of vehicle time.
    hidden = replace(SIMULATED, lost_lock=((150.0, 10.0),))
    report, _, log = mission(tmp_path, ROOT / "plans" / "tight-room-door.yaml", params=hidden)
    assert report.completed, report.reason
    events = [r["event"] for r in log]
    lost = next(r for r in log if r["event"] == "ts_lock_lost")
    back = next(r for r in log if r["event"] == "ts_relocked")
    assert lost["state"] == "lost" and 150.0 <= lost["t"] < 151.0
    moving = [r for r in log if r["event"] == "step_start" and r["t"] <= lost["t"]][-1]
    assert moving["kind"] == "line"  # mid-leg
    assert 160.0 <= back["t"] < 162.0
    assert events.count("ts_lock_lost") == 1
    assert all(s.error_m is not None and s.error_m < 0.005 for s in report.stations)


def test_an_instrument_that_disagrees_with_the_estimate_at_rest_stops_the_run(tmp_path):
    # The set-up is given 80 mm off where the instrument stands: every fix is 80 mm out.
    # (along the instrument's line of sight to the start, so that it still finds the prism)
    sight = math.atan2(2.0 - SIMULATED.y_m, 2.0 - SIMULATED.x_m)
    wrong = SiteFrame(
        SIMULATED.x_m + 0.08 * math.cos(sight),
        SIMULATED.y_m + 0.08 * math.sin(sight),
        SIMULATED.orientation_rad,
    )
    setup = replace(SETUP, method="given", frame=wrong, control_points=(), max_residual_m=0.1)
    report, _, log = mission(tmp_path, SMALL, setup=setup)
    assert not report.completed and report.cause is StopCause.INTEGRITY
    assert "from its estimate" in report.reason
    assert any(r["event"] == "ts_disagrees" for r in log)


def test_the_feed_relocks_on_the_estimate_outside_the_control_loop():
    hidden = replace(SIMULATED, lost_lock=((1.0, 2.0),))
    ts, _, world = opened(params=hidden)
    ts.set_up(*world.at)
    logged = []

    class Link:
        def __init__(self):
            self.sent = []

        def status(self):
            return SimpleNamespace(
                x_m=world.at[0],
                y_m=world.at[1],
                time_s=world.t,
                state=State.IDLE,
                left_speed_mps=0.0,
                right_speed_mps=0.0,
                covariance=None,
            )

        def send(self, command):
            self.sent.append(command)
            return None

    link = Link()
    feed = FixFeed(ts, link, lambda e, **d: logged.append(e), clock=world.clock, threaded=False)
    for k in range(40):
        world.t = 0.1 * k
        feed.pump()
    assert logged.count("ts_lock_lost") == 1 and logged.count("ts_relocked") == 1
    assert len(link.sent) > 15
    assert np.all([c.measurements[0].age_s >= 0 for c in link.sent])


def test_instrument_angles_agree_with_the_driver_frame():
    frame = SiteFrame(SIMULATED.x_m, SIMULATED.y_m, SIMULATED.orientation_rad)
    for x, y in [(5.0, 5.0), (-3.0, 2.0), (12.0, -4.0)]:
        east, north, hz = instrument_angles(SIMULATED, x, y)
        assert math.dist(frame.to_site(east, north), (x, y)) < 1e-9
        assert frame.hz_to(x, y) == pytest.approx(hz)


def test_the_driver_over_a_serial_line(tmp_path):
    # A pseudo-terminal stands in for the instrument's serial port: geocompy opens it
    # with pyserial as it would /dev/ttyUSB0, and the simulated instrument answers at
    # the other end.
    import os
    import threading

    from mission.instruments.total_station import connect_geocom

    world = World()
    sim = instrument(SIMULATED, world.clock, world.prism)
    controller, device = os.openpty()
    stop = threading.Event()

    def answer():
        buffer = b""
        while not stop.is_set():
            try:
                chunk = os.read(controller, 4096)
            except OSError:
                return
            buffer += chunk
            while b"\r\n" in buffer:
                line, buffer = buffer.split(b"\r\n", 1)
                text = line.decode("ascii").strip()
                if text:
                    os.write(controller, sim.handle(text).encode("ascii") + b"\r\n")

    threading.Thread(target=answer, daemon=True).start()
    try:
        conn, where = connect_geocom(f"serial://{os.ttyname(device)}?baud=115200", 5)
        assert "at 115200 baud" in where
        ts = GeoComTotalStation(conn, SETUP, world.clock)
        report = ts.set_up(*world.at)
        assert all(r.residual_m < 0.002 for r in report.residuals)
        assert ts.poll().fix is not None
        ts.close()
    finally:
        stop.set()
        os.close(device)
        os.close(controller)


def test_an_instrument_that_is_not_there_is_a_clear_error():
    from mission.instruments.total_station import connect_geocom

    with pytest.raises(TotalStationError, match="cannot reach the total station"):
        connect_geocom("serial:///dev/no-such-port?baud=9600", 1)


def test_run_and_sim_total_station_refuse_what_cannot_work(tmp_path):
    from typer.testing import CliRunner

    from mission.cli import app

    runner = CliRunner()
    plan = str(ROOT / "plans" / "tight-room-door.yaml")
    config = str(ROOT / "config" / "total-station-sim.yaml")

    def run(*args):
        return runner.invoke(app, ["run", plan, "--no-record", "--out", str(tmp_path / "r"), *args])

    result = run("--total-station", "geocom://127.0.0.1:7480")
    assert result.exit_code == 2 and "needs a vehicle over TCP" in result.output
    result = run("--total-station", "laser")
    assert result.exit_code == 2 and "not an instrument address" in result.output
    result = run("--total-station", "sim", "--vehicle", "tcp://127.0.0.1:9")
    assert result.exit_code == 2 and "geocom://HOST:PORT" in result.output
    real = tmp_path / "real.yaml"
    real.write_text(
        "total-station: 1\nsetup: {method: given, at: [0, 0], orientation: 0}\n", "utf-8"
    )
    result = runner.invoke(
        app, ["sim", "total-station", "--vehicle", "tcp://127.0.0.1:9", "--config", str(real)]
    )
    assert result.exit_code == 2 and "no 'simulated' section" in result.output
    result = runner.invoke(
        app,
        [
            "sim",
            "total-station",
            "--vehicle",
            "tcp://127.0.0.1:9",
            "--config",
            config,
            "--baud",
            "1234",
        ],
    )
    assert result.exit_code == 2 and "--baud must be" in result.output
    result = runner.invoke(
        app, ["sim", "total-station", "--vehicle", "tcp://127.0.0.1:9", "--config", config]
    )
    assert result.exit_code == 4 and "--vehicle tcp://127.0.0.1:9" in result.output
