"""One read/write cycle of the CANopen driver over the virtual bus, against the 50 ms period.

Each cycle: the driver's SYNC, the three TPDOs it brings back from the simulated
encoders and I/O module (their threads), the RPDO with the outputs, the host's
heartbeat; then the devices' period. Prints p50, p99 and max (JSON).

    python benchmarks/canopen_cycle.py --seconds 180
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from vehicle.drivers.canopen.config import (
    BusConfig,
    CanopenConfig,
    CountingDirection,
    EncoderConfig,
)
from vehicle.io import Outputs
from vehicle.sim.canopen_vehicle import CanopenSimVehicle
from vehicle.sim.model import PhysicalVehicle
from vehicle.sim.profile import paper_profile


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=180.0)
    args = parser.parse_args()
    config = CanopenConfig(
        bus=BusConfig(interface="virtual", channel="benchmark"),
        right_encoder=EncoderConfig(node_id=3, direction=CountingDirection.CCW),
    )
    v = CanopenSimVehicle(config, PhysicalVehicle(paper_profile(), np.random.default_rng(1)))
    samples: list[float] = []
    end = time.monotonic() + args.seconds
    try:
        while time.monotonic() < end:
            t0 = time.perf_counter()
            v.read()
            v.write(Outputs(1.0, 1.0, False, False))
            samples.append(time.perf_counter() - t0)
            v.advance(0.05)
    finally:
        late, failed = v.driver.late_frames, v.driver.failed_reads
        v.close()
    ms = np.array(samples) * 1000
    print(
        json.dumps(
            {
                "cycles": len(samples),
                "p50_ms": round(float(np.percentile(ms, 50)), 3),
                "p99_ms": round(float(np.percentile(ms, 99)), 3),
                "max_ms": round(float(ms.max()), 3),
                "budget_ms": 50.0,
                "read_deadline_ms": config.timing.read_deadline_s * 1000,
                "late_frames": late,
                "failed_reads": failed,
            }
        )
    )


if __name__ == "__main__":
    main()
