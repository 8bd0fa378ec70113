"""Opening a vehicle for a run: the in-process simulated one, or one over TCP.

``open_vehicle`` is what ``trackpilot run`` calls; its errors are typed
(:class:`VehicleOpenError`), and the simulated vehicle of a resumed run stands where
the checkpoint left the one before it.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path

from mission.files.records import Checkpoint, RunMeta
from mission.links.vehicle_link import InProcessLink, VehicleIdentity, VehicleLink
from mission.plan.check import site_geometry
from mission.plan.model import Plan
from vehicle import Controller, SetPose
from vehicle.calibration import VehicleCalibration, apply_calibration
from vehicle.errors import ExitCode, TrackpilotError
from vehicle.legs import LegPosition
from vehicle.params import CONTROLLERS, ControllerParams, improved_params
from vehicle.pose import Pose
from vehicle.sim.contact import SiteSolids, Solid
from vehicle.sim.experiments import run_rng, seeded_unit
from vehicle.sim.model import PhysicalVehicle
from vehicle.sim.profile import VehicleProfile
from vehicle.sim.total_station import TotalStation, TotalStationParams

__all__ = [
    "CONTROLLERS",
    "VehicleOpenError",
    "controller_params",
    "load_calibration",
    "open_simulated",
    "open_vehicle",
    "simulated_link",
    "site_solids",
]


class VehicleOpenError(TrackpilotError):
    """The vehicle cannot be opened; ``unreachable`` when it did not answer at all."""

    exit_code = ExitCode.USAGE

    def __init__(self, message: str, *, unreachable: bool = False) -> None:
        super().__init__(message, exit_code=ExitCode.LINK_LOST if unreachable else None)
        self.unreachable = unreachable


def controller_params(name: str, calibration: VehicleCalibration | None = None) -> ControllerParams:
    """The controller core's parameters: the paper's, or with the improved options;
    with a unit's calibration in place of the drawing's values when one is given."""
    params = (
        ControllerParams(improved=improved_params()) if name == "improved" else ControllerParams()
    )
    return params if calibration is None else apply_calibration(params, calibration)


def load_calibration(path: Path | None) -> VehicleCalibration | None:
    """A ``--calibration`` file (CalibrationError saying what is wrong), or None."""
    return None if path is None else VehicleCalibration.load(path)


def site_solids(plan: Plan) -> SiteSolids:
    """The plan's site as the simulated vehicle's bumper meets it: the walls,
    obstacles and boundary the checker names, and the footprint the plan gives."""
    boundary, things, _ = site_geometry(plan)
    return SiteSolids(
        [Solid(t.name, t.geometry) for t in things if t.kind.solid],
        boundary,
        length_m=plan.vehicle.length_m,
        width_m=plan.vehicle.width_m,
    )


def simulated_link(
    seed: int,
    start: Pose,
    *,
    resumes: int = 0,
    realtime: bool = False,
    controller: str = "paper",
    total_station: bool = False,
    calibration: VehicleCalibration | None = None,
    site: SiteSolids | None = None,
    adjust_unit: Callable[[VehicleProfile], VehicleProfile] | None = None,
) -> InProcessLink:
    """The in-process simulated vehicle of ``seed`` at ``start``, with a simulated
    total station tracking it when asked, and its bumper meeting ``site``;
    ``adjust_unit`` changes the seed's unit (a prediction of a calibrated one)."""
    unit, rng = seeded_unit(seed, resumes=resumes)
    if adjust_unit is not None:
        unit = adjust_unit(unit)
    station = (
        TotalStation(TotalStationParams(), run_rng(seed, "total_station", resumes))
        if total_station
        else None
    )
    vehicle = PhysicalVehicle(unit, rng, pose=start, total_station=station, site=site)
    link = InProcessLink(Controller(controller_params(controller, calibration)), vehicle)
    link.realtime = realtime
    return link


def open_simulated(
    plan: Plan,
    seed: int,
    checkpoint: Checkpoint | None,
    resumes: int = 0,
    realtime: bool = False,
    controller: str = "paper",
    total_station: bool = False,
    calibration: VehicleCalibration | None = None,
    adjust_unit: Callable[[VehicleProfile], VehicleProfile] | None = None,
) -> InProcessLink:
    """The in-process simulated vehicle for a fresh run, or restored from a checkpoint.

    A restored vehicle stands where the checkpoint left the one before it: at its true
    pose, with its legs as they were and its estimate as it was.
    """
    link_at = partial(
        simulated_link,
        seed,
        realtime=realtime,
        controller=controller,
        total_station=total_station,
        calibration=calibration,
        site=site_solids(plan),
        adjust_unit=adjust_unit,
    )
    if checkpoint is None:
        link = link_at(plan.start.pose)
        link.identity = VehicleIdentity(link.identity.unit, f"{plan.name}:{seed}")
        return link
    truth = checkpoint.truth or plan.start.pose
    link = link_at(truth, resumes=resumes)
    link.identity = VehicleIdentity(checkpoint.unit or link.identity.unit, checkpoint.session)
    link.vehicle.place(truth, legs_down=checkpoint.legs is not LegPosition.UP)
    link.runtime.tick()
    if checkpoint.pose_known:
        # It knew its pose when the run stopped, and it has stood still since.
        link.execute(SetPose(checkpoint.estimated, checkpoint.covariance))
    return link


def open_vehicle(
    address: str,
    plan: Plan,
    *,
    checkpoint: Checkpoint | None,
    meta: RunMeta,
    realtime: bool = False,
    secret_file: Path | None = None,
) -> VehicleLink:
    """The run's vehicle: ``sim`` (in this process, as the run's metadata says) or
    ``tcp://HOST:PORT`` (``trackpilot vehicle serve``)."""
    if address == "sim":
        return open_simulated(
            plan,
            meta.seed,
            checkpoint,
            meta.resumes,
            realtime,
            meta.controller,
            meta.total_station,
            VehicleCalibration(**meta.calibration) if meta.calibration else None,
        )
    if not address.startswith("tcp://"):
        raise VehicleOpenError(f"--vehicle must be 'sim' or tcp://HOST:PORT, not {address!r}")
    from mission.links.tcp import ControlRefused, TcpLink, parse_address

    try:
        host, port = parse_address(address)
    except ValueError as exc:
        raise VehicleOpenError(str(exc)) from None
    try:
        secret = secret_file.read_bytes().strip() if secret_file is not None else None
    except OSError as exc:
        raise VehicleOpenError(f"cannot read the secret file {secret_file}: {exc}") from None
    try:
        link = TcpLink.connect(host, port, secret=secret, holder=f"trackpilot run {plan.name!r}")
    except ControlRefused as exc:
        raise VehicleOpenError(f"the vehicle at {address} is not free: {exc}") from None
    except (OSError, ValueError) as exc:
        message = f"cannot reach the vehicle at {address}: {exc}"
        raise VehicleOpenError(message, unreachable=True) from None
    if link.simulated and checkpoint is None:
        # A served simulator starts wherever it was: put it at the plan's start, so
        # that its truth is in the site's frame.
        refused = link.place_simulated(plan.start.pose, site_solids(plan))
        if refused:
            link.close()
            raise VehicleOpenError(f"cannot place the simulated vehicle at the start: {refused}")
    return link
