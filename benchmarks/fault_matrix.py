"""The transfer fault matrix: every fault × operation × client, over many relay seeds, judged by the vehicle.

Run (MAVSDK's MissionRawServer as the vehicle, in this process, loopback only):

    python benchmarks/fault_matrix.py --seeds 20
    python benchmarks/fault_matrix.py --items 100 --faults loss20dup5 --ops verify --seeds 20
    python benchmarks/fault_matrix.py --clients mavsdk,mavproxy --ops upload --seeds 20

or against ArduPlane / PX4 SITL (started here inside a private network namespace, its MAVLink port as
UDP through the relay; `arduplane` / `px4` found as `mission-planner fly` finds them):

    python benchmarks/fault_matrix.py --vehicle arduplane --seeds 5

Each run puts a `FaultyRelay` (tests/mavlink_relay.py: seeded loss, duplication, reordering, delay,
jitter, a cut, targeted drops) between the client and the vehicle, runs one operation with the CLI's
120 s deadline (20 s on a cut link, which can only fail; MAVProxy is waited for 30 s), and then asks
the vehicle itself what it holds (MAVSDK: the mission its server stored or the clear it saw; SITL: a
download over a second, clean link). A run is a *success* when the client said
done and the vehicle agrees, a *false success* when the client said done and the vehicle does not hold
that (or a download returned something the vehicle does not hold), a *false failure* when the client
said it failed and the vehicle holds exactly the mission (or was cleared), and a *failure* otherwise.
Prints one row per fault × operation × client and writes them as CSV (`--out`).

Clients: `ours` (mission_planner's pymavlink client), `mavsdk` (MAVSDK's own mission_raw upload /
download: `--via mavsdk`), `mavproxy` (MAVProxy's `wp load`, upload only: a separate installation,
`--mavproxy PATH` or `mavproxy.py` on PATH; it says "Sent all N waypoints" when it has sent the last
item, before any ACK, and that is what it reports as done).
"""

from __future__ import annotations

import argparse
import csv
import os
import random
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from mavlink_relay import Faults, FaultyRelay, MavsdkVehicle, frame  # noqa: E402

from mission_planner.errors import MissionPlannerError  # noqa: E402
from mission_planner.mission import Mission, MissionItem  # noqa: E402

DEADLINE_S = 120.0  # upload's and download's own default (--timeout)
CUT_DEADLINE_S = 20.0  # a cut link can only fail: it is given less
MAVPROXY_WAIT_S = 30.0  # MAVProxy has no deadline of its own; a load not said done by then is a failure
MISSION_ACK, MISSION_COUNT, MISSION_REQUEST, MISSION_REQUEST_INT = 47, 44, 40, 51


def _once(test):
    """A drop_if that drops the first datagram `test` selects, and nothing else."""
    done = []

    def drop(direction: int, data: bytes) -> bool:
        if not done and test(direction, data):
            done.append(1)
            return True
        return False
    return drop


def _withheld_request(seq: int, seconds: float):
    """Drop every request for item `seq` (MISSION_REQUEST_INT or ArduPilot's MISSION_REQUEST, either way: the
    vehicle's in an upload, ours in a download) during `seconds` after the first one."""
    first: list[float] = []

    def drop(direction: int, data: bytes) -> bool:
        msgid, p = frame(data)
        if msgid in (MISSION_REQUEST, MISSION_REQUEST_INT) and int.from_bytes(p[0:2], "little") == seq:
            first.append(first[0] if first else time.monotonic())
            return time.monotonic() - first[0] < seconds
        return False
    return drop


def faults_for(name: str, seed: int, items: int) -> Faults:
    """The relay's faults for a case name and a seed."""
    rng = random.Random(seed * 7919 + 17)
    if name == "clean":
        return Faults(seed=seed)
    if name == "loss10":
        return Faults(drop=0.10, seed=seed)
    if name == "loss20dup5":
        return Faults(drop=0.20, duplicate=0.05, seed=seed)
    if name == "loss30dup5":
        return Faults(drop=0.30, duplicate=0.05, seed=seed)
    if name == "reorder":
        return Faults(drop=0.05, reorder=0.15, jitter_s=0.05, seed=seed)
    if name == "delay":
        return Faults(delay_s=0.15, jitter_s=0.10, seed=seed)
    if name == "cut":
        return Faults(cut_after=rng.randint(10, 2 * items), seed=seed)
    if name == "final_ack":  # the first MISSION_ACK of the operation, either way
        return Faults(drop_if=_once(lambda d, data: frame(data)[0] == MISSION_ACK), seed=seed)
    if name == "first_count":
        return Faults(drop_if=_once(lambda d, data: frame(data)[0] == MISSION_COUNT), seed=seed)
    if name == "nth_request":
        return Faults(drop_if=_withheld_request(rng.randint(1, items - 1), 3.0), seed=seed)
    raise SystemExit(f"--faults: unknown fault {name!r}")


FAULTS = ["clean", "loss10", "loss20dup5", "loss30dup5", "reorder", "delay", "cut", "final_ack", "first_count",
          "nth_request"]
OPS = ["upload", "verify", "download", "clear"]


def mission_for(run: int, items: int, firmware: str, full: bool = False) -> Mission:
    """A mission unique to this run (so that a stale one on the vehicle never matches); with `full`, also a
    geofence (an inclusion polygon around it, 4 vertices) and 3 rally points, each unique to the run too."""
    alt = 100.0 + (run % 997) * 0.37
    its = [MissionItem(16, 3, (0.0, 0.0, 0.0, 0.0), 47.397742 + i * 1e-4, 8.545594 + i * 2e-5, alt + i)
           for i in range(items)]
    home = (47.397742, 8.545594, 488.0) if firmware == "ardupilot" else None
    mission = Mission(items=its, home=home, firmware=firmware)
    if full:
        d = 0.02 + (run % 97) * 1e-5
        mission.fence = [MissionItem(5001, 5, (4.0, 0, 0, 0), 47.397742 + a * d, 8.545594 + b * d, 0.0)
                         for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        # (whole metres: ArduPilot keeps a rally altitude as an int16 of metres, which verify allows for)
        mission.rally = [MissionItem(5100, 6, (0, 0, 0, 0), 47.3978 + k * 1e-3 + d * 1e-2, 8.5456 - k * 1e-3,
                                     60.0 + k + run % 20) for k in range(3)]
    return mission


def same_items(a: list[MissionItem], b: list[MissionItem]) -> bool:
    """The same commands at the same places (to the 1e-7 degree MAVLink carries) and altitudes (to the
    centimetre ArduPilot keeps)."""
    return len(a) == len(b) and all(
        x.command == y.command and abs(x.x - y.x) <= 1.5e-7 and abs(x.y - y.y) <= 1.5e-7
        and abs(x.z - y.z) <= 0.011 for x, y in zip(a, b, strict=True))


def same_plan(a: Mission, b: Mission, types: tuple[int, ...]) -> bool:
    """The same items of every type in `types` (0 mission, 1 fence, 2 rally)."""
    return all(same_items(a.of_type(t), b.of_type(t)) for t in types)


# -- vehicles ---------------------------------------------------------------------------------------------
class MavsdkTarget:
    """MAVSDK's MissionRawServer in this process."""

    firmware = "px4"  # MAVSDK's server keeps items as sent, with no ArduPilot home item

    def __init__(self) -> None:
        self.v = MavsdkVehicle()
        time.sleep(1.2)  # it ignores a MISSION_COUNT in its first second
        self.port = self.v.port
        self.relay_kwargs = {"vehicle_port": self.port}

    def holds(self, types: tuple[int, ...] = (0,)) -> Mission | None:
        if types != (0,):
            raise SystemExit("--plan full: MAVSDK's MissionRawServer holds missions only; use a SITL vehicle")
        if not self.v.incoming or self.v.incoming[-1][0] != "SUCCESS":
            return None
        return Mission(items=[MissionItem(r.command, r.frame, (r.param1, r.param2, r.param3, r.param4), r.x / 1e7,
                                          r.y / 1e7, r.z) for r in self.v.incoming[-1][1]])

    def load(self, mission: Mission) -> None:
        from mission_planner.mavlink import upload
        upload(mission, self.v.url, refusal_wait_s=0.0, home_tolerance_m=None)

    def clears(self, types: tuple[int, ...] = (0,)) -> int:
        return self.v.cleared

    def close(self) -> None:
        self.v.close()


class SitlTarget:
    """ArduPlane or PX4 SITL, its MAVLink port as UDP towards the relay; a clean second link for the truth."""

    def __init__(self, firmware: str, workdir: Path) -> None:
        from mission_planner.sitl.runner import arduplane_defaults, find_binary, px4_etc

        self.firmware = "ardupilot" if firmware == "arduplane" else "px4"
        binary = find_binary(firmware)
        if binary is None:
            raise SystemExit(f"--vehicle {firmware}: no {firmware} SITL binary found (set ARDUPILOT_SITL / PX4_SITL)")
        self.log = open(workdir / "sitl.log", "w")
        if firmware == "arduplane":
            cmd = [str(binary), "--model", "plane", "--speedup", "5", "--home", "47.397742,8.545594,488,0", "-I0",
                   "--defaults", arduplane_defaults(binary), "--serial0", "tcp:0", "--serial2",
                   "udpclient:127.0.0.1:14560"]
            env, self.truth_url, self.relay_kwargs = dict(os.environ), "tcp:127.0.0.1:5760", {
                "vehicle_port": None, "vehicle_side_port": 14560}
        else:
            rootfs = workdir / "rootfs"
            rootfs.mkdir()
            cmd = [str(binary), "-d", str(px4_etc(binary)), "-w", str(rootfs)]
            env = dict(os.environ, PX4_SIMULATOR="sihsim", PX4_SIM_MODEL="sihsim_airplane", PX4_SYS_AUTOSTART="10041")
            # PX4's GCS link sends to 14550 from 18570; its onboard link (14580 → 14540) is the clean one
            self.truth_url, self.relay_kwargs = "udpin:127.0.0.1:14540", {"vehicle_port": None,
                                                                         "vehicle_side_port": 14550}
        self.proc = subprocess.Popen(cmd, cwd=workdir, stdout=self.log, stderr=subprocess.STDOUT, env=env,
                                     start_new_session=True)
        from mission_planner.mavlink.vehicle import open_vehicle
        link = open_vehicle(self.truth_url, heartbeat_timeout_s=90)
        t = time.monotonic()
        while time.monotonic() - t < 120:  # ArduPilot answers NO_SPACE until it has booted
            gps = link.conn.recv_match(type="GPS_RAW_INT", blocking=True, timeout=1)
            if gps is not None and gps.fix_type >= 3:
                break
        link.close()
        self.cleared = 0

    def holds(self, types: tuple[int, ...] = (0,)) -> Mission | None:
        from mission_planner.mavlink import download
        return download(self.truth_url, heartbeat_timeout_s=30, mission_types=types).mission

    def load(self, mission: Mission) -> None:
        from mission_planner.mavlink import upload
        upload(mission, self.truth_url, refusal_wait_s=0.0, home_tolerance_m=None)

    def clears(self, types: tuple[int, ...] = (0,)) -> int:
        held = self.holds(types)
        return 0 if any(held.of_type(t) for t in types) else 1

    def close(self) -> None:
        import signal
        try:
            os.killpg(self.proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        self.proc.wait(timeout=10)
        self.log.close()


# -- clients ----------------------------------------------------------------------------------------------
def run_client(client: str, op: str, url: str, mission: Mission, mavproxy: str | None, workdir: Path,
               deadline_s: float = DEADLINE_S, types: tuple[int, ...] = (0,)):
    """(said done, what a download returned or None, seconds, the client's error or "")."""
    from mission_planner.mavlink import clear, download, upload

    t = time.monotonic()
    try:
        if client == "mavproxy":
            return _mavproxy_load(mavproxy, url, mission, workdir), None, time.monotonic() - t, ""
        via = "mavsdk" if client == "mavsdk" else "pymavlink"
        if op in ("upload", "verify"):
            upload(mission, url, verify=op == "verify", via=via, timeout_s=deadline_s, refusal_wait_s=0.0,
                   home_tolerance_m=None, heartbeat_timeout_s=10)
            return True, None, time.monotonic() - t, ""
        if op == "download":
            got = download(url, via=via, timeout_s=deadline_s, heartbeat_timeout_s=10, mission_types=types)
            return True, got.mission, time.monotonic() - t, ""
        clear(url, timeout_s=deadline_s, heartbeat_timeout_s=10, mission_types=types)
        return True, None, time.monotonic() - t, ""
    except (MissionPlannerError, TimeoutError) as exc:
        return False, None, time.monotonic() - t, str(exc)[:300]


def _mavproxy_load(mavproxy: str | None, url: str, mission: Mission, workdir: Path) -> bool:
    from mission_planner.export import write_mission

    if mavproxy is None:
        raise SystemExit("--clients mavproxy: MAVProxy not found (pip install MAVProxy in its own environment and "
                         "give --mavproxy PATH/mavproxy.py)")
    path = workdir / "mission.waypoints"
    write_mission(mission, path, "waypoints")
    n = len(mission.items) + 1
    # `wp load` is typed once MAVProxy has met the vehicle: given with --cmd at start it is sent before the
    # heartbeat and the list is dropped when the vehicle appears ("Request for bad ... (max 0)").
    proc = subprocess.Popen([mavproxy, f"--master={url}"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, cwd=workdir)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    said = typed = False
    t = time.monotonic()
    try:
        while time.monotonic() - t < MAVPROXY_WAIT_S and not said:
            if not typed and any("Detected vehicle" in line for line in list(lines)):
                proc.stdin.write(f"wp load {path}\n")
                proc.stdin.flush()
                typed = True
            said = any(f"Sent all {n} waypoints" in line for line in list(lines))  # what it reports as done
            time.sleep(0.05)
        if said:
            time.sleep(1.0)  # let its last datagrams through before it goes
    finally:
        proc.kill()
        proc.wait()
    return said


# -- one case ---------------------------------------------------------------------------------------------
@dataclass
class Outcome:
    said_done: bool
    truth: bool
    seconds: float
    detail: str = ""

    @property
    def verdict(self) -> str:
        if self.said_done:
            return "success" if self.truth else "false success"
        return "false failure" if self.truth else "failure"


def run_case(target, client: str, op: str, fault: str, seed: int, items: int, run: int, mavproxy, workdir,
             types: tuple[int, ...] = (0,)) -> Outcome:
    """One run; `types` (0 mission, 1 fence, 2 rally) are what is uploaded, downloaded or cleared and judged."""
    mission = mission_for(run, items, target.firmware, full=types != (0,))
    sent_view = mission
    if client == "mavproxy" and target.firmware != "ardupilot":
        # MAVProxy sends the file's home line as item 0, as it does to ArduPilot
        sent_view = Mission(items=[MissionItem(16, 0, (0, 0, 0, 0), 0.0, 0.0, 0.0)] + list(mission.items))
    if op in ("download", "clear"):
        target.load(mission)
    cleared_before = target.clears(types) if op == "clear" and isinstance(target, MavsdkTarget) else 0
    deadline = CUT_DEADLINE_S if fault == "cut" else DEADLINE_S
    with FaultyRelay(faults=faults_for(fault, seed, items), lifetime_s=deadline + 30, **target.relay_kwargs) as relay:
        if target.relay_kwargs.get("vehicle_port") is None:
            t = time.monotonic()
            while relay._veh_addr is None and time.monotonic() - t < 5:
                time.sleep(0.05)
        said, got, seconds, detail = run_client(client, op, relay.url, mission, mavproxy, workdir, deadline, types)
    time.sleep(0.2)
    held = target.holds(types)
    if op in ("upload", "verify"):
        truth = held is not None and (same_plan(held, sent_view, types) or
                                      (client == "mavproxy" and same_items(held.items[1:], mission.items)))
    elif op == "download":
        truth = (held is not None and got is not None and same_plan(got, held, types)
                 and same_plan(held, mission, types))
        if not said:
            truth = False  # a download that failed is a failure, never "false"
    elif isinstance(target, MavsdkTarget):
        truth = target.clears(types) > cleared_before
    else:
        truth = held is not None and not any(held.of_type(t) for t in types)
    return Outcome(said, truth, seconds, detail)


def print_table(paths: list[Path]) -> None:
    """One Markdown row per vehicle × fault × operation × client of the runs in `paths`."""
    groups: dict[tuple, list[dict]] = {}
    for path in paths:
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                key = (row["vehicle"], row["fault"], row["op"], row["client"], row["items"])
                groups.setdefault(key, []).append(row)
    print("| vehicle | fault | operation | client | items | seeds | success | false success | false failure | "
          "failure | median s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for (vehicle, fault, op, client, items), rows in groups.items():
        n = {v: sum(r["verdict"] == v for r in rows) for v in ("success", "false success", "false failure", "failure")}
        med = statistics.median(float(r["seconds"]) for r in rows)
        print(f"| {vehicle} | {fault} | {op} | {client} | {items} | {len(rows)} | {n['success']} | "
              f"{n['false success']} | {n['false failure']} | {n['failure']} | {med:.2f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--vehicle", choices=["mavsdk", "arduplane", "px4"], default="mavsdk")
    parser.add_argument("--seeds", type=int, default=20, help="relay seeds per case (default 20)")
    parser.add_argument("--first-seed", type=int, default=101, help="seeds the tests do not use (default 101)")
    parser.add_argument("--items", type=int, default=30)
    parser.add_argument("--faults", default=",".join(FAULTS))
    parser.add_argument("--ops", default=",".join(OPS), help="upload, verify (upload + verify), download, clear")
    parser.add_argument("--clients", default="ours", help="ours, mavsdk, mavproxy (comma-separated)")
    parser.add_argument("--plan", choices=["mission", "full"], default="mission",
                        help="mission: mission items only; full: also a geofence (4 vertices) and 3 rally points, "
                             "each uploaded, downloaded and cleared with the same engine (SITL vehicles)")
    parser.add_argument("--mavproxy", default=shutil.which("mavproxy.py"))
    parser.add_argument("--out", type=Path, help="CSV of every run")
    parser.add_argument("--table", type=Path, nargs="+", metavar="CSV",
                        help="print the Markdown table of earlier runs' CSVs (docs/transfer.md) and stop")
    args = parser.parse_args()
    if args.table:
        print_table(args.table)
        return
    if args.vehicle != "mavsdk":
        from mission_planner.sitl.runner import in_private_netns
        if not in_private_netns():  # SITL only ever in a private network namespace
            os.execvp("unshare", ["unshare", "-n", "sh", "-c", 'ip link set lo up && exec "$0" "$@"', sys.executable,
                                  *sys.argv])
    workdir = Path(tempfile.mkdtemp(prefix="fault-matrix-"))
    target = MavsdkTarget() if args.vehicle == "mavsdk" else SitlTarget(args.vehicle, workdir)
    types = (0,) if args.plan == "mission" else (0, 1, 2)
    if types != (0,) and (args.vehicle == "mavsdk" or args.clients != "ours"):
        raise SystemExit("--plan full: a SITL vehicle (--vehicle arduplane or px4) and --clients ours")
    rows = []
    run = 0
    out = open(args.out, "w", newline="") if args.out else None  # written row by row: a stopped run keeps them
    writer = None
    try:
        print(f"{'fault':12s} {'op':9s} {'client':9s} {'ok':>4s} {'false ok':>8s} {'false fail':>10s} {'fail':>5s} "
              f"{'median s':>9s}", flush=True)
        for fault in args.faults.split(","):
            for op in args.ops.split(","):
                for client in args.clients.split(","):
                    if client == "mavproxy" and op != "upload" or client == "mavsdk" and op == "clear":
                        continue
                    outcomes = []
                    for seed in range(args.first_seed, args.first_seed + args.seeds):
                        run += 1
                        o = run_case(target, client, op, fault, seed, args.items, run, args.mavproxy, workdir, types)
                        outcomes.append(o)
                        vehicle = args.vehicle + ("" if types == (0,) else "+fence+rally")
                        rows.append({"vehicle": vehicle, "fault": fault, "op": op, "client": client, "seed": seed,
                                     "items": args.items, "verdict": o.verdict, "seconds": round(o.seconds, 3),
                                     "detail": o.detail})
                        if out is not None:
                            if writer is None:
                                writer = csv.DictWriter(out, fieldnames=list(rows[0]))
                                writer.writeheader()
                            writer.writerow(rows[-1])
                            out.flush()
                    count = {v: sum(o.verdict == v for o in outcomes)
                             for v in ("success", "false success", "false failure", "failure")}
                    med = statistics.median(o.seconds for o in outcomes)
                    print(f"{fault:12s} {op:9s} {client:9s} {count['success']:4d} {count['false success']:8d} "
                          f"{count['false failure']:10d} {count['failure']:5d} {med:9.2f}", flush=True)
    finally:
        target.close()
        if out is not None:
            out.close()
        shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    main()
