"""The total station's set-up file (YAML), read like plans: every problem at its
file:line:column, nothing guessed (docs/instruments.md).

``setup`` is what trackpilot knows: how the instrument is set up (a resection on the
control points, or a given set-up checked on them) and the fixes' uncertainty and
rate. ``simulated``, when present, is only for ``trackpilot sim total-station``:
where the simulated instrument really stands, and how it behaves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

from mission.common.findings import Finding
from mission.common.reader import Keys, Reader, format_version, parse_located
from mission.common.yaml_source import Node, read_text
from mission.instruments.total_station import ControlPoint, SiteFrame, StationSetup
from vehicle.sim.geocom import InstrumentParams

__all__ = ["InstrumentConfig", "load_instrument_config", "parse_instrument_config"]

FORMAT_VERSION = 1
METHODS = {"resection": "resection", "given": "given"}


@dataclass
class InstrumentConfig:
    """The set-up, and the simulated instrument when the file describes one."""

    setup: StationSetup | None
    simulated: InstrumentParams | None = None
    findings: list[Finding] = field(default_factory=list)

    @property
    def usable(self) -> bool:
        return self.setup is not None


def _degrees(r: Reader, node: Node, what: str) -> float:
    return math.radians(r.number(node, what, low=-360.0, high=360.0, unit="°"))


def _control(r: Reader, node: Node, what: str) -> tuple[ControlPoint, ...]:
    items = r.sequence(node, what, max_items=50, noun="control point")
    points = []
    for i, item in enumerate(items):
        k = Keys(r, item, f"control point {i + 1}", ("name", "at"))
        name = k("name", r.text, f"CP{i + 1}")
        x, y = k("at", r.point, (0.0, 0.0))
        k.done()
        points.append(ControlPoint(name, x, y))
    names = [p.name for p in points]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise r.error(node.mark, f"{what}: {', '.join(twice)} named twice: each needs its own")
    return tuple(points)


def _setup(r: Reader, node: Node, what: str) -> StationSetup:
    k = Keys(
        r,
        node,
        what,
        ("method", "at", "orientation"),
        ("control-points", "max-residual", "sigma", "poll-rate", "timeout"),
    )
    method = k("method", r.choice(METHODS), "given")
    x, y = k("at", r.point, (0.0, 0.0))
    orientation = k("orientation", partial(_degrees, r), 0.0)
    none: tuple[ControlPoint, ...] = ()
    control = k("control-points", partial(_control, r), none)
    limit = k("max-residual", partial(r.number, low=0.0005, high=0.1, unit="m"), 0.005)
    sigma = k("sigma", partial(r.number, low=0.0001, high=0.1, unit="m"), 0.0015)
    rate = k("poll-rate", partial(r.number, low=0.2, high=50.0, unit="Hz"), 10.0)
    timeout = k("timeout", r.whole(1, 30), 2)
    k.done()
    if method == "resection" and len(control) < 2:
        raise r.error(
            k.mark("control-points"),
            f"{what}: a resection needs two control points at least (three to check it), "
            f"has {len(control)}",
        )
    return StationSetup(
        method="resection" if method == "resection" else "given",
        frame=SiteFrame(x, y, orientation),
        control_points=control,
        max_residual_m=limit,
        sigma_m=sigma,
        poll_hz=rate,
        timeout_s=timeout,
    )


def _lost_lock(r: Reader, node: Node, what: str) -> tuple[tuple[float, float], ...]:
    items = r.sequence(node, what, max_items=100, noun="window")
    out = []
    for i, item in enumerate(items):
        k = Keys(r, item, f"{what} {i + 1}", ("at", "for"))
        at = k("at", partial(r.number, low=0.0, unit="s"), 0.0)
        span = k("for", partial(r.number, low=0.0, low_open=True, unit="s"), 1.0)
        k.done()
        out.append((at, span))
    return tuple(out)


def _simulated(
    r: Reader, node: Node, what: str, control: tuple[ControlPoint, ...]
) -> InstrumentParams:
    k = Keys(r, node, what, ("at", "orientation"), ("noise", "edm-lag", "lost-lock", "busy-every"))
    x, y = k("at", r.point, (0.0, 0.0))
    orientation = k("orientation", partial(_degrees, r), 0.0)
    noise = k("noise", partial(r.number, low=0.0, high=0.1, unit="m"), 0.001)
    lag = k("edm-lag", partial(r.number, low=0.0, high=1.0, unit="s"), 0.03)
    always: tuple[tuple[float, float], ...] = ()
    lost = k("lost-lock", partial(_lost_lock, r), always)
    busy = k("busy-every", r.whole(0, 1000), 0)
    k.done()
    return InstrumentParams(
        x_m=x,
        y_m=y,
        orientation_rad=orientation,
        control_prisms=tuple((p.name, p.x_m, p.y_m) for p in control),
        sigma_m=noise,
        edm_lag_s=lag,
        lost_lock=lost,
        busy_every=busy,
    )


def _read(r: Reader, root: Node) -> tuple[StationSetup, InstrumentParams | None]:
    k = Keys(r, root, "the set-up file", ("total-station", "setup"), ("simulated",), prefix="")
    k("total-station", format_version(r, "total-station", FORMAT_VERSION), FORMAT_VERSION)
    setup = k("setup", partial(_setup, r), None)
    control = setup.control_points if setup is not None else ()
    simulated = k("simulated", partial(_simulated, r, control=control), None)
    k.done()
    assert setup is not None  # k.done() raised otherwise
    return setup, simulated


def parse_instrument_config(text: str) -> InstrumentConfig:
    """A set-up file from YAML text."""
    read, findings = parse_located(text, Reader(), _read)
    if read is None or any(f.severity == "error" for f in findings):
        return InstrumentConfig(None, None, findings)
    return InstrumentConfig(read[0], read[1], findings)


def load_instrument_config(path: Path) -> InstrumentConfig:
    """A set-up file; ``PlanFileError`` when it cannot be read at all."""
    text = read_text(
        path,
        what="total-station set-up",
        empty_hint="a set-up file needs 'total-station: 1' and 'setup' (see "
        "config/total-station-sim.yaml and docs/instruments.md)",
    )
    return parse_instrument_config(text)
