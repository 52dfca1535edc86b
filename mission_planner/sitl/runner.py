"""Find, start and always stop ArduPlane and PX4 SITL, at the scenario's start, inside a private network namespace.

- Binaries: `ARDUPILOT_SITL` / `PX4_SITL` (the binary, or a build or source folder holding it), else
  `arduplane` / `px4` on PATH. ArduPlane also needs the plane model's defaults (`plane.parm` from
  ArduPilot's Tools/autotest/models; `ARDUPILOT_SITL_DEFAULTS` names it), PX4 its `etc` folder
  (`PX4_SITL_ETC`, else `etc` beside the binary's `bin`).
- Home: the scenario's start lat/lon, the ground there from the DEM (AMSL), heading the bearing to the
  first waypoint (ArduPlane's takeoff runs along it; PX4 SIH always starts facing north).
- Network: a SITL listens on TCP (ArduPlane 5760/5762/5763) or UDP (PX4 18570 → 14550) ports; it must
  run where nothing but loopback exists. `reexec_in_netns` runs this program again under
  `unshare -n` with only `lo` up, so that the SITL and the MAVLink client share that namespace;
  `SitlProcess` refuses to start a SITL anywhere else.
- Stopping: each SITL runs in its own process group, killed (SIGTERM, then SIGKILL) on exit, error or
  Ctrl-C, and asked to die with its parent (PR_SET_PDEATHSIG) should this process be killed outright.
"""

from __future__ import annotations

import ctypes
import fcntl
import math
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mission_planner.errors import LinkError, SitlError

NETNS_ENV = "MISSION_PLANNER_NETNS"
ENV_BINARY = {"arduplane": "ARDUPILOT_SITL", "px4": "PX4_SITL"}
BINARY_NAME = {"arduplane": "arduplane", "px4": "px4"}
BUILD_SUBPATHS = {"arduplane": ("arduplane", "bin/arduplane", "build/sitl/bin/arduplane"),
                  "px4": ("px4", "bin/px4", "build/px4_sitl_default/bin/px4")}
ARDUPLANE_MAIN_URL = "tcp:127.0.0.1:5760"  # SERIAL0; the SITL waits for this connection before it runs
ARDUPLANE_SECOND_URL = "tcp:127.0.0.1:5762"  # SERIAL1, MAVLink 2
PX4_MAIN_URL = "udpin:127.0.0.1:14550"  # the GCS link: PX4 sends from 18570 to 14550
PX4_SECOND_URL = "udpin:127.0.0.1:14540"  # the onboard/API link: PX4 sends from 14580 to 14540


def find_binary(firmware: str) -> Path | None:
    """The SITL binary for `firmware` from its environment variable or PATH, or None."""
    env = os.environ.get(ENV_BINARY[firmware], "").strip()
    if env:
        path = Path(env).expanduser()
        if path.is_dir():
            for sub in BUILD_SUBPATHS[firmware]:
                if (path / sub).is_file() and os.access(path / sub, os.X_OK):
                    return (path / sub).resolve()
            return None
        return path.resolve() if path.is_file() and os.access(path, os.X_OK) else None
    found = shutil.which(BINARY_NAME[firmware])
    return Path(found).resolve() if found else None


def require_binary(firmware: str) -> Path:
    """find_binary or a SitlError saying how to get one."""
    path = find_binary(firmware)
    if path is None:
        var = ENV_BINARY[firmware]
        where = os.environ.get(var)
        detail = f"{var}={where!r} is not an executable (or a build folder holding one)" if where else \
            f"no {BINARY_NAME[firmware]!r} on PATH and {var} is not set"
        raise SitlError(f"--sitl {firmware}: {detail}; see sitl/README.md for building it")
    return path


def arduplane_defaults(binary: Path) -> Path:
    """ArduPilot's plane.parm (the `plane` model's defaults) for `binary`."""
    env = os.environ.get("ARDUPILOT_SITL_DEFAULTS", "").strip()
    if env:
        path = Path(env).expanduser()
        if not path.is_file():
            raise SitlError(f"ARDUPILOT_SITL_DEFAULTS={env!r}: no such file")
        return path
    candidates = [binary.parents[i] / "Tools/autotest/models/plane.parm" for i in range(1, min(5, len(binary.parents)))]
    candidates += [binary.parent / "plane.parm", binary.parents[1] / "ardupilot/plane.parm",
                   Path("/opt/sitl/ardupilot/plane.parm")]
    for path in candidates:
        if path.is_file():
            return path
    raise SitlError(f"{binary}: cannot find plane.parm (Tools/autotest/models/plane.parm of the ArduPilot tree); "
                    "set ARDUPILOT_SITL_DEFAULTS to it")


def px4_etc(binary: Path) -> Path:
    """The `etc` folder (init scripts, airframes) of a px4_sitl_default build."""
    env = os.environ.get("PX4_SITL_ETC", "").strip()
    path = Path(env).expanduser() if env else binary.parent.parent / "etc"
    if not (path / "init.d-posix").is_dir():
        raise SitlError(f"{path}: not a PX4 SITL etc folder (no init.d-posix); set PX4_SITL_ETC")
    return path


# What `fly` has PX4's logger record (interval ms; 0: every update): what `validate` reads
# (`logs.readers._read_ulg`: position, attitude, arming and mode, mission progress) and what explains a
# flight (setpoints, TECS, the estimator's local position, home, landing, failsafes), instead of the
# default profile's hundreds of topics (a 15-minute SIH flight logged 1.9 GB). PX4's logger takes a
# topic list from <storage>/etc/logging/logger_topics.txt in place of SDLOG_PROFILE when that file
# exists (`LoggedTopics::initialize_logged_topics`, `add_topics_from_file`: "<topic> [<interval>
# [<instance>]]" per line).
PX4_LOGGED_TOPICS = {
    "vehicle_global_position": 100, "vehicle_gps_position": 200, "vehicle_attitude": 100,
    "vehicle_status": 200, "mission_result": 0, "vehicle_local_position": 200,
    "position_setpoint_triplet": 500, "tecs_status": 200, "vehicle_land_detected": 0, "home_position": 0,
    "failsafe_flags": 1000, "airspeed_validated": 500, "vehicle_command": 0, "vehicle_command_ack": 0,
}


def px4_etc_with_logging(etc: Path, workdir: Path) -> Path:
    """A copy of PX4's `etc` for one run: its entries linked, plus logging/logger_topics.txt
    (PX4_LOGGED_TOPICS). PX4 links the rootfs's `etc` to the folder given with -d, so the build's own
    `etc` is never written."""
    own = workdir / "etc"
    own.mkdir(exist_ok=True)
    for entry in etc.iterdir():
        if entry.name != "logging" and not (own / entry.name).exists():
            (own / entry.name).symlink_to(entry.resolve())
    (own / "logging").mkdir(exist_ok=True)
    lines = ["# written by mission-planner fly: what validate reads, at these intervals (ms)"]
    lines += [f"{topic} {interval}" for topic, interval in PX4_LOGGED_TOPICS.items()]
    from mission_planner.export.atomic import atomic_write_text

    atomic_write_text(own / "logging" / "logger_topics.txt", "\n".join(lines) + "\n")
    return own


# --- home -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Home:
    """Where a SITL starts: lat, lon (degrees), ground alt AMSL (m), heading (degrees true)."""

    lat: float
    lon: float
    alt: float
    heading: float

    def arg(self) -> str:
        """ArduPilot's --home LAT,LON,ALT,HDG."""
        return f"{self.lat:.7f},{self.lon:.7f},{self.alt:.2f},{self.heading:.1f}"


def bearing_deg(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Initial great-circle bearing from point 1 to point 2, degrees in [0, 360)."""
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dl = math.radians(lon2 - lon1)
    y = math.sin(dl) * math.cos(p2)
    x = math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl)
    return math.degrees(math.atan2(y, x)) % 360.0


def home_for(scenario, mission) -> Home:
    """Home at the scenario's start on the DEM's ground, facing the mission's first waypoint away from it."""
    lat, lon = float(scenario.start_lla[0]), float(scenario.start_lla[1])
    ground = float(np.asarray(scenario.terrain.elevation_latlon(lat, lon, strict=False)).reshape(-1)[0])
    if not math.isfinite(ground):
        raise SitlError(f"{scenario.path}: the DEM has no ground height at the start {lat:.6f}, {lon:.6f}")
    heading = 0.0
    for item in mission.items:
        if not item.is_position or (item.x == 0 and item.y == 0):
            continue
        if abs(item.x - lat) < 1e-6 and abs(item.y - lon) < 1e-6:
            continue  # a takeoff at home itself
        heading = bearing_deg(lat, lon, item.x, item.y)
        break
    return Home(lat, lon, round(ground, 2), round(heading, 1))


# --- network namespace ----------------------------------------------------------------------------
def network_interfaces() -> list[str]:
    """The network interfaces of this process's network namespace (/proc/self/net/dev; /sys/class/net shows
    the namespace sysfs was mounted in)."""
    try:
        lines = Path("/proc/self/net/dev").read_text().splitlines()[2:]
    except OSError:
        return []
    return sorted(line.split(":", 1)[0].strip() for line in lines if ":" in line)


def _loopback_up() -> bool:
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            raw = fcntl.ioctl(sock.fileno(), 0x8913, struct.pack("16sh", b"lo", 0))  # SIOCGIFFLAGS
    except OSError:
        return False
    return bool(struct.unpack("16sh", raw[:18])[1] & 0x1)  # IFF_UP


def in_private_netns() -> bool:
    """True inside a network namespace holding only loopback, which is up."""
    return network_interfaces() == ["lo"] and _loopback_up()


def reexec_in_netns(argv: list[str]) -> int:
    """Run `python -m mission_planner ARGV` again inside a new network namespace with only `lo` up; its exit code.

    The child gets the terminal's Ctrl-C itself (same process group) and stops its SITL; this parent
    only waits for it.
    """
    unshare = shutil.which("unshare")
    if unshare is None or shutil.which("ip") is None:
        raise SitlError("--sitl needs the `unshare` and `ip` commands (util-linux, iproute2) to run the SITL in a "
                        "private network namespace")
    script = 'ip link set lo up || exit 97; exec "$@"'
    cmd_tail = ["bash", "-c", script, "bash", sys.executable, "-m", "mission_planner", *argv]
    env = dict(os.environ, **{NETNS_ENV: "1"})
    last = ""
    for flags in (["-n"], ["-r", "-n"]):  # as root; else as a user-namespace root (unprivileged)
        probe = subprocess.run([unshare, *flags, "true"], capture_output=True, text=True)
        if probe.returncode != 0:
            last = probe.stderr.strip()
            continue
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:  # the child must not inherit the ignored SIGINT: it is the one that stops the SITL on Ctrl-C
            return subprocess.call([unshare, *flags, *cmd_tail], env=env,
                                   preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        finally:
            signal.signal(signal.SIGINT, old)
    raise SitlError(f"cannot create a private network namespace with unshare: {last or 'refused'}")


def _die_with_parent() -> None:  # runs in the child between fork and exec
    os.setsid()
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


# --- processes ------------------------------------------------------------------------------------
class SitlProcess:
    """One SITL process in its own process group; a context manager that always stops it."""

    def __init__(self, firmware: str, binary: Path, home: Home, workdir: Path, params, speedup: float = 1.0):
        self.firmware = firmware
        self.binary = Path(binary)
        self.home = home
        self.workdir = Path(workdir)
        self.params = params  # sitl.params.ParamSet
        self.speedup = float(speedup)
        self.proc: subprocess.Popen | None = None
        self.console = self.workdir / f"{firmware}-console.log"
        self.param_file: Path | None = None

    @property
    def main_url(self) -> str:
        """The link the flight is followed on."""
        return ARDUPLANE_MAIN_URL if self.firmware == "arduplane" else PX4_MAIN_URL

    @property
    def second_url(self) -> str:
        """A second MAVLink port, for the upload while the main link stays open."""
        return ARDUPLANE_SECOND_URL if self.firmware == "arduplane" else PX4_SECOND_URL

    def command(self) -> tuple[list[str], dict[str, str]]:
        """The command line and the extra environment."""
        if self.firmware == "arduplane":
            defaults = arduplane_defaults(self.binary)
            self.param_file = self.params.write(self.workdir / "vehicle.parm")
            cmd = [str(self.binary), "--model", "plane", "--speedup", f"{self.speedup:g}", "--defaults",
                   f"{defaults},{self.param_file}", "--home", self.home.arg(), "-I0"]
            return cmd, {}
        etc = px4_etc_with_logging(px4_etc(self.binary), self.workdir)
        self.param_file = self.params.write(self.workdir / "vehicle.params")
        env = {"PX4_SIMULATOR": "sihsim", "PX4_SIM_MODEL": "sihsim_airplane", "PX4_SYS_AUTOSTART": "10041",
               "PX4_HOME_LAT": f"{self.home.lat:.7f}", "PX4_HOME_LON": f"{self.home.lon:.7f}",
               "PX4_HOME_ALT": f"{self.home.alt:.2f}", "PX4_SIM_SPEED_FACTOR": f"{self.speedup:g}",
               **self.params.env()}
        rootfs = self.workdir / "rootfs"
        rootfs.mkdir(exist_ok=True)
        return [str(self.binary), "-d", str(etc), "-w", str(rootfs)], env

    def start(self) -> SitlProcess:
        """Start it (only inside a private network namespace)."""
        if not in_private_netns():
            raise SitlError(f"refusing to start {self.firmware} SITL outside a private network namespace "
                            f"(interfaces here: {', '.join(network_interfaces()) or 'none'}); `mission-planner fly "
                            "--sitl` creates one itself")
        self.workdir.mkdir(parents=True, exist_ok=True)
        cmd, extra = self.command()
        log = open(self.console, "wb")
        try:
            self.proc = subprocess.Popen(cmd, cwd=self.workdir, stdin=subprocess.DEVNULL, stdout=log,
                                         stderr=subprocess.STDOUT, env=dict(os.environ, **extra),
                                         preexec_fn=_die_with_parent)
        except OSError as exc:
            raise SitlError(f"cannot start {cmd[0]}: {exc.strerror or exc}") from None
        finally:
            log.close()
        time.sleep(0.5)
        if self.proc.poll() is not None:
            raise LinkError(f"{self.firmware} SITL exited at once (status {self.proc.returncode}): "
                            f"{self.console_tail()}")
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def console_tail(self, n: int = 8) -> str:
        """The last lines the SITL printed."""
        try:
            lines = self.console.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return " | ".join(line.strip() for line in lines[-n:] if line.strip())

    def stop(self, grace_s: float = 5.0) -> None:
        """SIGTERM its process group, SIGKILL what is left after `grace_s`."""
        proc, self.proc = self.proc, None
        if proc is None:
            return
        for sig, wait in ((signal.SIGTERM, grace_s), (signal.SIGKILL, 5.0)):
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                proc.wait(timeout=wait)
                break
            except subprocess.TimeoutExpired:
                continue
        try:  # members of the group still alive after the leader exited
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass

    def logs(self) -> list[Path]:
        """The autopilot's own logs: ArduPlane DataFlash logs/*.BIN, PX4 rootfs/log/**/*.ulg (oldest first)."""
        if self.firmware == "arduplane":
            found = list((self.workdir / "logs").glob("*.BIN"))
        else:
            found = list((self.workdir / "rootfs" / "log").rglob("*.ulg"))
        return sorted(found, key=lambda p: p.stat().st_mtime)

    def __enter__(self) -> SitlProcess:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
