"""Time a 500-item mission upload (and verify) over loopback UDP to MAVSDK's MissionRawServer.

Run: python benchmarks/bench_upload.py [--items 500] [--repeat 5]. For our pymavlink client and for
MAVSDK's own `mission_raw.upload_mission` (`--via mavsdk`) on the same server, prints the best of
`--repeat` runs of each phase beside its target (issue #13: upload ≤ 0.15 s, upload + verify ≤ 0.3 s):

- connect: open the link until the autopilot's first HEARTBEAT (it sends one a second, so 0–1 s
  whatever the client does; not part of the targets, as MAVSDK's figure is for a connected system);
- transfer: MISSION_COUNT to the final MISSION_ACK;
- transfer + verify: the same plus downloading and comparing every item.

Loopback only (127.0.0.1).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from mavlink_relay import MavsdkVehicle  # noqa: E402

from mission_planner.mavlink import upload  # noqa: E402
from mission_planner.mission import Mission, MissionItem  # noqa: E402

TARGETS = {"transfer": 0.15, "transfer + verify": 0.30}


def main() -> None:
    """Upload N items R times per client and print the timings and targets."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--items", type=int, default=500)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    items = [MissionItem(16, 3, (0.0, 0.0, 0.0, 0.0), 47.39 + i * 1e-4, 8.54 + i * 1e-5, 100.0 + i % 50)
             for i in range(args.items)]
    vehicle = MavsdkVehicle()
    time.sleep(1.2)
    try:
        for via in ("pymavlink", "mavsdk"):
            phases: dict[str, list[float]] = {"connect": [], "transfer": [], "transfer + verify": [], "total": []}
            for verify in (False, True):
                for _ in range(args.repeat):
                    before = len(vehicle.incoming)
                    r = upload(Mission(items=items), vehicle.url, verify=verify, refusal_wait_s=0.0, via=via)
                    t = time.monotonic()
                    while len(vehicle.incoming) == before and time.monotonic() - t < 2.0:
                        time.sleep(0.01)  # MAVSDK calls back from its own thread
                    got = vehicle.incoming[-1] if len(vehicle.incoming) > before else ("none", [])
                    assert got[0] == "SUCCESS" and len(got[1]) == args.items, f"the vehicle holds {len(got[1])} items"
                    phases["connect"].append(r.timings_s["connect"])
                    if verify:
                        phases["transfer + verify"].append(r.timings_s["transfer"] + r.timings_s["verify"])
                        phases["total"].append(r.elapsed_s)
                    else:
                        phases["transfer"].append(r.timings_s["transfer"])
            print(f"{via}: {args.items} items to MAVSDK MissionRawServer over loopback UDP, best (median) of "
                  f"{args.repeat}")
            for name, values in phases.items():
                target = TARGETS.get(name)
                verdict = "" if target is None else (f"  target ≤ {target:.2f} s: "
                                                     f"{'met' if min(values) <= target else 'NOT met'}")
                print(f"  {name:18s} {min(values):6.3f} s ({statistics.median(values):.3f}){verdict}")
    finally:
        vehicle.close()


if __name__ == "__main__":
    main()
