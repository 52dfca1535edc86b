"""SITL parameter files derived from a scenario's vehicle, one per firmware.

| vehicle limit                   | ArduPlane        | PX4            |
|---------------------------------|------------------|----------------|
| max_bank_deg                    | ROLL_LIMIT_DEG   | FW_R_LIM       |
| max_climb_rate_ms               | TECS_CLMB_MAX    | FW_T_CLMB_MAX, FW_T_CLMB_R_SP |
| max_sink_rate_ms                | TECS_SINK_MAX    | FW_T_SINK_MAX, FW_T_SINK_R_SP |
| airspeed_ms                     | AIRSPEED_CRUISE  | FW_AIRSPD_TRIM |
| acceptance_radius_m             | WP_RADIUS        | NAV_ACC_RAD    |
| takeoff_pitch_deg               | (NAV_TAKEOFF p1) | FW_TKO_PITCH_MIN |

Values outside a parameter's documented range are clamped to it and said so in `notes`. ArduPilot
files are `NAME VALUE` lines (what `--defaults` and MAVProxy's `param load` read); PX4 files are
`param set NAME VALUE` lines (a PX4 shell script; `runner` also passes them as `PX4_PARAM_NAME`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

from mission_planner.errors import MissionPlannerError

FIRMWARES = ("arduplane", "px4")

# (min, max) of each parameter as the firmware documents it.
RANGES = {
    "ROLL_LIMIT_DEG": (0.0, 90.0),
    "TECS_CLMB_MAX": (0.1, 20.0),
    "TECS_SINK_MAX": (0.0, 20.0),
    "AIRSPEED_CRUISE": (5.0, 100.0),
    "WP_RADIUS": (1.0, 32767.0),
    "FW_R_LIM": (35.0, 65.0),
    "FW_T_CLMB_MAX": (0.5, 15.0),
    "FW_T_SINK_MAX": (2.0, 15.0),
    "FW_T_CLMB_R_SP": (0.1, 15.0),
    "FW_T_SINK_R_SP": (0.1, 15.0),
    "FW_AIRSPD_TRIM": (0.5, 40.0),
    "FW_TKO_PITCH_MIN": (0.0, 45.0),
    "NAV_ACC_RAD": (0.05, 200.0),
}
# PX4 refuses a trim airspeed outside [FW_AIRSPD_MIN, FW_AIRSPD_MAX]; the SIH airplane's maximum is 20 m/s.
PX4_AIRSPEED_MAX_DEFAULT = 20.0


@dataclass
class ParamSet:
    """Parameters for one firmware, in the order written, with notes on any value clamped."""

    firmware: str
    values: dict[str, float]
    notes: list[str] = field(default_factory=list)

    def text(self) -> str:
        """The file's text (see the module docstring for the formats)."""
        head = [f"# {self.firmware} parameters derived by mission-planner from the scenario's [vehicle]"]
        head += [f"# note: {n}" for n in self.notes]
        if self.firmware == "arduplane":
            body = [f"{name} {_fmt(value)}" for name, value in self.values.items()]
        else:
            body = [f"param set {name} {_fmt(value)}" for name, value in self.values.items()]
        return "\n".join(head + body) + "\n"

    def env(self) -> dict[str, str]:
        """PX4_PARAM_NAME=value pairs, which PX4's rcS applies with `param set` at boot."""
        return {f"PX4_PARAM_{name}": _fmt(value) for name, value in self.values.items()}

    def write(self, path: str | os.PathLike) -> Path:
        """Write the file (.parm for ArduPlane, .params for PX4 by convention)."""
        from mission_planner.export.atomic import atomic_write_text

        path = Path(path)
        try:
            atomic_write_text(path, self.text())
        except MissionPlannerError as exc:
            raise MissionPlannerError(f"cannot write the parameter file: {exc}") from None
        return path


def _fmt(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else f"{value:.3f}".rstrip("0").rstrip(".")


def _clamp(name: str, value: float, notes: list[str], why: str) -> float:
    lo, hi = RANGES[name]
    if not math.isfinite(value):
        raise MissionPlannerError(f"[vehicle]: {why} gives {name} = {value}, not a number")
    out = min(max(value, lo), hi)
    if out != value:
        notes.append(f"{name} {value:.3g} ({why}) is outside {lo:g}..{hi:g}: set to {out:g}")
    return round(out, 3)


def derive_params(vehicle, firmware: str) -> ParamSet:
    """The ParamSet for `firmware` ("arduplane" or "px4") from a scenario's `Vehicle`."""
    if firmware not in FIRMWARES:
        raise MissionPlannerError(f"--sitl {firmware!r}: expected one of {', '.join(FIRMWARES)}")
    v = float(vehicle.airspeed_ms)
    climb = float(vehicle.max_climb_rate_ms)
    sink = float(vehicle.max_sink_rate_ms)
    bank = float(vehicle.max_bank_deg)
    radius = float(vehicle.acceptance_radius_m)
    why_c = "max_climb_rate_ms"
    why_s = "max_sink_rate_ms"
    notes: list[str] = []
    if firmware == "arduplane":
        values = {
            "ROLL_LIMIT_DEG": _clamp("ROLL_LIMIT_DEG", bank, notes, "max_bank_deg"),
            "TECS_CLMB_MAX": _clamp("TECS_CLMB_MAX", climb, notes, why_c),
            "TECS_SINK_MAX": _clamp("TECS_SINK_MAX", sink, notes, why_s),
            "AIRSPEED_CRUISE": _clamp("AIRSPEED_CRUISE", v, notes, "airspeed_ms"),
            "WP_RADIUS": _clamp("WP_RADIUS", radius, notes, "acceptance_radius_m"),
        }
    else:
        values = {
            "FW_R_LIM": _clamp("FW_R_LIM", bank, notes, "max_bank_deg"),
            "FW_T_CLMB_MAX": _clamp("FW_T_CLMB_MAX", climb, notes, why_c),
            "FW_T_SINK_MAX": _clamp("FW_T_SINK_MAX", sink, notes, why_s),
            # In auto modes PX4's altitude reference climbs and sinks at these target rates (defaults 3 and
            # 2 m/s), not at the limits above (`TECSAltitudeReferenceModel::update`): the airframe's rates.
            "FW_T_CLMB_R_SP": _clamp("FW_T_CLMB_R_SP", climb, notes, why_c),
            "FW_T_SINK_R_SP": _clamp("FW_T_SINK_R_SP", sink, notes, why_s),
            "FW_AIRSPD_TRIM": _clamp("FW_AIRSPD_TRIM", v, notes, "airspeed_ms"),
            "NAV_ACC_RAD": _clamp("NAV_ACC_RAD", radius, notes, "acceptance_radius_m"),
            # PX4 stores no NAV_TAKEOFF pitch (param1); its fixed-wing takeoff takes this parameter.
            "FW_TKO_PITCH_MIN": _clamp("FW_TKO_PITCH_MIN", float(vehicle.takeoff_pitch_deg), notes,
                                       "takeoff_pitch_deg"),
        }
        if values["FW_AIRSPD_TRIM"] > PX4_AIRSPEED_MAX_DEFAULT:
            values["FW_AIRSPD_MAX"] = round(values["FW_AIRSPD_TRIM"] * 1.25, 1)
            notes.append(f"FW_AIRSPD_MAX raised to {values['FW_AIRSPD_MAX']:g} so that the trim airspeed is "
                         "within PX4's limits")
    return ParamSet(firmware, values, notes)
