"""Time a 500-item mission upload (and verify) over loopback UDP to MAVSDK's MissionRawServer.

Run: python benchmarks/bench_upload.py [--items 500] [--repeat 3]. Prints seconds per upload and
items per second, without and with the verifying download. Loopback only (127.0.0.1).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from mavlink_relay import MavsdkVehicle  # noqa: E402

from mission_planner.mavlink import upload  # noqa: E402
from mission_planner.mission import Mission, MissionItem  # noqa: E402


def main() -> None:
    """Upload N items R times and print the timings."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--items", type=int, default=500)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    items = [MissionItem(16, 3, (0.0, 0.0, 0.0, 0.0), 47.39 + i * 1e-4, 8.54 + i * 1e-5, 100.0 + i % 50)
             for i in range(args.items)]
    vehicle = MavsdkVehicle()
    time.sleep(1.2)
    try:
        for verify in (False, True):
            times = []
            for _ in range(args.repeat):
                result = upload(Mission(items=items), vehicle.url, verify=verify, refusal_wait_s=0.0)
                times.append(result.elapsed_s)
            best = min(times)
            label = "upload + verify" if verify else "upload"
            print(f"{label}: {args.items} items over loopback UDP in {best:.2f} s best of {args.repeat} "
                  f"({args.items / best:.0f} items/s; all runs: {', '.join(f'{t:.2f}' for t in times)} s)")
    finally:
        vehicle.close()


if __name__ == "__main__":
    main()
