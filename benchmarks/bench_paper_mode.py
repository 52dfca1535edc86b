"""DCA*PSO in the paper's mode beside the enhanced defaults: F's terms of each final route.

    python benchmarks/bench_paper_mode.py [--seeds 4] [--particles 100] [--iterations 100] [--divisions 6]

Paper mode switches off the six additions (`feasibility_first`, `pbest_context`, `gbest_context`,
`dc_swarm`, `dc_repair`, `pbest_to_gbest`); both solve the paper's problem (clearance 0) on cases II
(Nw 20) and III (Nw 100). For every run: F, feasibility, the six terms and the metres inside threats, so
that one sees where the paper's F (a threat penetration charged only its share of the threats' summed
diameters, without a penalty constant) prefers a route through threats to the feasible one.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mission_planner.cost import Problem  # noqa: E402
from mission_planner.optimizers import run_optimizer  # noqa: E402
from mission_planner.scenario import load_scenario  # noqa: E402

PAPER = {"feasibility_first": False, "pbest_context": False, "gbest_context": False, "dc_swarm": False,
         "dc_repair": False, "pbest_to_gbest": False}
CASES = (("II", "paper_case_ii.toml", 20), ("III", "paper_case_iii.toml", 100))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--particles", type=int, default=100)
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--divisions", type=int, default=6)
    args = ap.parse_args()
    for case, name, nw in CASES:
        sc = load_scenario(ROOT / "examples" / name)
        p = Problem(sc, n_waypoints=nw, divisions=args.divisions)
        print(f"case {case}: |T-S| {p.direct_m / 1000:.1f} km, {len(p.threats)} threats, J_threat normalised by "
              f"{p.threat_norm / 1000:.1f} km (the sum of their diameters)")
        for label, params in (("paper mode", PAPER), ("enhanced", {})):
            for seed in range(args.seeds):
                r = run_optimizer("dcastar-pso", p, seed=seed, iterations=args.iterations, particles=args.particles,
                                  **params)
                t = p.terms(r.route[None])
                inside = float(p.metrics(r.route[None]).inside.sum())
                print(f"  {label:10s} seed {seed}: F {r.cost:.4f} feasible {r.feasible}; length {t['length'][0]:.4f} "
                      f"altitude {t['altitude'][0]:.4f} threat {t['threat'][0]:.4f} ({inside / 1000:.2f} km inside) "
                      f"collision {t['collision'][0]:.2f} turn {t['turn'][0]:.2f} slope {t['slope'][0]:.2f}; "
                      f"{r.evaluations} evaluations")


if __name__ == "__main__":
    main()
