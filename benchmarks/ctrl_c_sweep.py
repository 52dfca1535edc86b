"""Ctrl-C at every moment of a plan: each ends `interrupted` (130, nothing written) or, after the command's end,
with the command's own status and its mission.

    python benchmarks/ctrl_c_sweep.py [--moments 36] [--rounds 2] [SCENARIO.toml]

One unmeasured `plan` gives the command's length; then SIGINT is sent at `moments` moments spread from 0.1 s
after the process starts to 0.3 s past that length (the imports, the planner, the proof, the file written,
the interpreter's shutdown), `rounds` times, each to a fresh `python -m mission_planner plan` (SIGINT at
its default in the child, as from a terminal). A run is right when it ends `interrupted` with status 130
and no mission, or with status 0 and the mission when the signal came after the command had ended; any
other ending (a traceback, a signal death such as -2, a half-written file) is listed and the script exits 1.
The test suite holds the deterministic cases (`tests/test_hostile_input.py`: SIGINT in the first moments,
inside a weakref callback, after the command ended); this is the sweep across the whole command.
"""

from __future__ import annotations

import argparse
import collections
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _plan(scenario: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "mission_planner", "plan", str(scenario), "-o", str(out)],
                            cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", type=Path, default=ROOT / "examples" / "jacksboro.toml")
    ap.add_argument("--moments", type=int, default=36)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "m.plan"
        t = time.perf_counter()
        proc = _plan(args.scenario, out)
        proc.communicate(timeout=600)
        length = time.perf_counter() - t
        if proc.returncode != 0:
            sys.exit(f"{args.scenario}: the plan itself ended with status {proc.returncode}")
        out.unlink()
        moments = [0.1 + k * (length + 0.2) / max(args.moments - 1, 1) for k in range(args.moments)]
        print(f"plan {args.scenario.name}: {length:.2f} s; SIGINT at {args.moments} moments from 0.10 to "
              f"{moments[-1]:.2f} s, {args.rounds} rounds")
        endings: collections.Counter = collections.Counter()
        wrong = []
        for _ in range(args.rounds):
            for delay in moments:
                proc = _plan(args.scenario, out)
                time.sleep(delay)
                proc.send_signal(signal.SIGINT)
                _, err = proc.communicate(timeout=600)
                text = err.decode(errors="replace")
                if (proc.returncode, text) == (130, "interrupted\n") and not out.exists():
                    endings["interrupted, 130, nothing written"] += 1
                elif proc.returncode == 0 and out.exists() and "Traceback" not in text:
                    endings["ended before the signal: 0, mission written"] += 1
                else:
                    endings["WRONG"] += 1
                    wrong.append((round(delay, 2), proc.returncode, out.exists(), text[-400:]))
                out.unlink(missing_ok=True)
    for what, n in endings.most_common():
        print(f"  {n:>4}  {what}")
    for w in wrong:
        print("  wrong:", w)
    print(f"target: every ending right; {'met' if not wrong else 'NOT met'}")
    sys.exit(1 if wrong else 0)


if __name__ == "__main__":
    main()
