"""The long fuzz run of the CLI: cases drawn as tests/test_fuzz_cli.py draws them (tests/fuzz_cases.py), each
run as its own `python -m mission_planner` process with a per-case timeout, for a given wall time.

    PYTHONPATH=. python benchmarks/fuzz_cli.py [--minutes 5] [--seed 0] [--jobs 2] [--timeout 60] [--keep DIR]

Prints, per family, the cases tried, their exit statuses and the problems found (tracebacks, hangs past the
timeout, exit statuses other than 0/1/2, errors of more than one line); each problem case is kept under --keep
(its files and command line) to be replayed. Exit status 1 when any problem was found.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests import fuzz_cases  # noqa: E402


def run_case(family: str, argv: list[str], files: dict[str, bytes], timeout_s: float, keep: Path | None,
             index: int) -> tuple[str, str, list[str]]:
    """(family, outcome, problems): outcome is "exit N" or "hang"."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MISSION_PLANNER_OFFLINE": "1"}
    with tempfile.TemporaryDirectory(prefix="fuzz.") as tmp:
        args = fuzz_cases.materialise(argv, files, Path(tmp))
        try:
            res = subprocess.run([sys.executable, "-m", "mission_planner", *args], cwd=tmp, env=env,
                                 stdin=subprocess.DEVNULL, capture_output=True, timeout=timeout_s)
            outcome = f"exit {res.returncode}"
            found = fuzz_cases.problems(res.returncode, res.stdout.decode("utf-8", "replace"),
                                        res.stderr.decode("utf-8", "replace"))
            err = res.stderr.decode("utf-8", "replace")
        except subprocess.TimeoutExpired:
            outcome, found, err = "hang", [f"hang (> {timeout_s:g} s)"], ""
        except (ValueError, OSError) as exc:  # an argument no exec can pass (a NUL byte): not a case
            return family, "not run", [] if "null byte" in str(exc) else [f"could not run: {exc}"]
        if found and keep is not None:
            case = keep / f"{index:05d}-{family}"
            shutil.copytree(tmp, case / "files", dirs_exist_ok=True)
            (case / "case.json").write_text(json.dumps({"family": family, "argv": argv, "problems": found,
                                                        "stderr": err[-4000:]}, indent=1))
    return family, outcome, found


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=60.0, help="per case, seconds")
    ap.add_argument("--keep", type=Path, default=Path("fuzz-out"), help="folder for the problem cases")
    a = ap.parse_args()
    a.keep.mkdir(parents=True, exist_ok=True)
    rnd = random.Random(a.seed)
    lock = threading.Lock()
    outcomes: dict[str, Counter] = defaultdict(Counter)
    problems: dict[str, Counter] = defaultdict(Counter)
    examples: list[str] = []
    end = time.monotonic() + 60 * a.minutes
    index = 0

    def worker(seed: int) -> None:
        nonlocal index
        local = random.Random(seed)
        while time.monotonic() < end:
            with lock:
                index += 1
                k = index
            family = fuzz_cases.FAMILIES[k % len(fuzz_cases.FAMILIES)]
            family, argv, files = fuzz_cases.draw_case(local, family)
            fam, outcome, found = run_case(family, argv, files, a.timeout, a.keep, k)
            with lock:
                outcomes[fam][outcome] += 1
                outcomes[fam]["tried"] += 1
                for p in found:
                    problems[fam][p.split(" (")[0] if p.startswith("hang") else p] += 1
                if found and len(examples) < 20:
                    examples.append(f"{fam}: {found} {argv}")

    started = time.monotonic()
    with ThreadPoolExecutor(a.jobs) as pool:
        for f in [pool.submit(worker, rnd.randrange(2**32)) for _ in range(a.jobs)]:
            f.result()
    wall = time.monotonic() - started

    cols = ["family", "tried", "exit 0", "exit 1", "exit 2", "other exit", "tracebacks", "hangs", "bad error lines"]
    print(f"fuzz: {sum(c['tried'] for c in outcomes.values())} cases in {wall:.0f} s, seed {a.seed}, {a.jobs} jobs, "
          f"timeout {a.timeout:g} s per case")
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    total = Counter()
    for fam in fuzz_cases.FAMILIES:
        c, p = outcomes[fam], problems[fam]
        other = sum(v for k, v in c.items() if k.startswith("exit ") and k not in ("exit 0", "exit 1", "exit 2"))
        bad = sum(v for k, v in p.items() if "error line" in k)
        row = [c["tried"], c["exit 0"], c["exit 1"], c["exit 2"], other, p["traceback"], p["hang"], bad]
        total.update(dict(zip(cols[1:], row, strict=True)))
        print(f"| {fam} | " + " | ".join(map(str, row)) + " |")
    print("| all | " + " | ".join(str(total[k]) for k in cols[1:]) + " |")
    for line in examples:
        print("problem:", line)
    return 1 if any(problems.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
