"""A regression guard for the speed benchmarks, against a stored baseline (not a timed test).

Machines differ and a shared one drifts by 2× from hour to hour, so each figure is stored and compared
as a multiple of a calibration loop timed in the same process (`calibrate`: a fixed compiled loop of
arithmetic and random reads over 8 MB, the kinds of work the kernels do). `check` prints the figure
against its baseline and says "REGRESSION" when it is more than `TOLERANCE` slower; `--save-baseline`
on a benchmark writes the current figures to `benchmarks/baseline.json` (commit it with the change
that made them).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

BASELINE = Path(__file__).resolve().parent / "baseline.json"
TOLERANCE = 0.5  # 50 % slower than the baseline (in calibration units) is a regression: the units themselves
# drift by ±30 % on a shared machine


def calibrate(repeat: int = 15) -> float:
    """Seconds of the calibration loop (best of `repeat`)."""
    from numba import njit

    @njit(cache=True)
    def loop(a, idx):  # pragma: no cover - compiled
        s = 0.0
        for k in range(idx.shape[0]):
            v = a[idx[k]]
            s += (v * 0.5) ** 0.5
        return s

    rng = np.random.default_rng(0)
    a = rng.random(1 << 20)
    idx = rng.integers(0, a.size, 1 << 20)
    loop(a, idx)
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        loop(a, idx)
        best = min(best, time.perf_counter() - t)
    return best


def check(name: str, seconds: float, unit: float, save: bool = False) -> str:
    """Compare `seconds` (lower is better) in units of `unit` (the calibration) with the baseline."""
    data = json.loads(BASELINE.read_text()) if BASELINE.exists() else {}
    ratio = seconds / unit
    if save:
        data[name] = ratio
        BASELINE.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
        return f"{name}: {ratio:.1f} calibration units (saved as the baseline)"
    if name not in data:
        return f"{name}: {ratio:.1f} calibration units (no baseline stored)"
    change = ratio / data[name] - 1.0
    verdict = "REGRESSION" if change > TOLERANCE else "ok"
    return f"{name}: {ratio:.1f} calibration units, baseline {data[name]:.1f} ({change:+.0%}): {verdict}"
