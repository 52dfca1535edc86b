"""Every mission `plan` writes, and every fixture plan, uploaded and verified on ArduPlane or PX4 SITL.

For the examples × the firmware's endings and altitude frames × planner seeds, `plan` writes a `.plan`;
it is read back from the file and uploaded with verify (`mission_planner.mavlink.upload`, as
`mission-planner upload` does) to the SITL over loopback inside a private network namespace. Then every
QGroundControl plan of `../shared/fixtures/plans`. One row per file: exit status as the CLI would give it
(0 verified, 1 refused by the vehicle, 2 refused before sending: the reason), seconds.

    python benchmarks/sitl_uploads.py --sitl arduplane [--seeds 1,2] [--scenarios examples/jacksboro.toml ...]
    python benchmarks/sitl_uploads.py --sitl px4

The SITL's home is not the scenario's (it stays where the SITL starts), so the home-altitude preflight is
off (`home_tolerance_m=None`) and, for terrain-frame items, the vehicle's terrain check too
(`allow_missing_terrain`): what is tested is that the vehicle takes and holds the mission exactly.
Target (issue "Mission transfer that never reports a false success or a false failure"): every planned
mission exit 0; every fixture the firmware can hold exit 0, the others exit 2 before sending.
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT / "tests"))

VARIANTS = {"arduplane": [("rtl", "amsl"), ("land", "terrain"), ("loiter", "relative")],
            "px4": [("land", "relative"), ("loiter", "amsl"), ("land", "amsl")]}
SCENARIOS = ["examples/jacksboro.toml", "examples/paper_case_i.toml", "examples/paper_case_iv.toml"]


def upload_row(url: str, path: Path, firmware: str) -> tuple[int, str, float]:
    from mission_planner.errors import MissionFileError, MissionPlannerError
    from mission_planner.export import read_mission
    from mission_planner.mavlink import upload

    t = time.monotonic()
    try:
        mission = read_mission(path)
    except MissionFileError as exc:
        return 2, f"not a mission file: {str(exc)[:120]}", time.monotonic() - t
    try:
        result = upload(mission, url, home_tolerance_m=None, allow_missing_terrain=True, heartbeat_timeout_s=30)
        ok = result.verified
        return (0 if ok else 1), f"verified {result.counts}", time.monotonic() - t
    except MissionPlannerError as exc:
        return exc.exit_code, str(exc).splitlines()[0][:160], time.monotonic() - t


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sitl", choices=["arduplane", "px4"], required=True)
    parser.add_argument("--seeds", default="1,2")
    parser.add_argument("--scenarios", nargs="+", default=SCENARIOS)
    args = parser.parse_args()
    from mission_planner.sitl.runner import in_private_netns
    if not in_private_netns():
        os.execvp("unshare", ["unshare", "-n", "sh", "-c", 'ip link set lo up && exec "$0" "$@"', sys.executable,
                              *sys.argv])
    from click.testing import CliRunner
    from fault_matrix import SitlTarget

    from mission_planner.cli import main as cli

    work = Path(tempfile.mkdtemp(prefix="sitl-uploads-"))
    firmware = "ardupilot" if args.sitl == "arduplane" else "px4"
    files: list[tuple[str, Path]] = []
    for scenario in args.scenarios:
        for seed in args.seeds.split(","):
            for ending, frame in VARIANTS[args.sitl]:
                name = f"{Path(scenario).stem}-s{seed}-{ending}-{frame}"
                out = work / f"{name}.plan"
                r = CliRunner().invoke(cli, ["plan", str(ROOT / scenario), "-o", str(out), "--seed", seed, "--firmware",
                                             firmware, "--ending", ending, "--altitude-frame", frame])
                if r.exit_code == 0:
                    files.append((f"planned {name}", out))
                else:
                    print(f"| planned {name} | not written: plan exit {r.exit_code} (no flyable mission) | | |",
                          flush=True)
    shared = ROOT.parent / "shared" / "fixtures" / "plans"
    files += [(f"fixture {Path(p).name}", Path(p)) for p in sorted(glob.glob(str(shared / "*.plan")))]
    target = SitlTarget(args.sitl, work)
    counts: dict[int, int] = {}
    try:
        print(f"| file ({args.sitl} SITL) | exit | what | s |\n|---|---|---|---|", flush=True)
        for label, path in files:
            code, what, seconds = upload_row(target.truth_url, path, firmware)
            counts[code] = counts.get(code, 0) + 1
            print(f"| {label} | {code} | {what} | {seconds:.1f} |", flush=True)
    finally:
        target.close()
    print(f"\nexit statuses: {dict(sorted(counts.items()))} over {len(files)} files")


if __name__ == "__main__":
    main()
