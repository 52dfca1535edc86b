"""From a sweep's `results.csv` and `runs.jsonl`: the paper's tables (`tables.md`), Wilcoxon rank-sum tests,
convergence and route figures, and `docs/benchmarks.md` with the side-by-side against the paper.

Statistics per configuration (the paper's columns): min, mean and sample std (ddof = 1) of the final F;
Gc min and Gc mean over the runs whose gbest became feasible (Gc = the first iteration with a feasible
gbest, 0 = the initial swarm); FR = feasible runs / runs. Wilcoxon rank-sum (`scipy.stats.ranksums`,
two-sided) of DCA*PSO's final F against each baseline's, per table and case.
"""

from __future__ import annotations

import math
import os
import re
import time
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mission_planner.bench.suite import (
    DCASTAR,
    EXAMPLES_DIR,
    PROBLEM_STATEMENT,
    RESULTS_CSV,
    RUNS_JSONL,
    SWEEP_JSON,
    Key,
    read_results,
    read_runs,
    row_key,
)
from mission_planner.errors import MissionPlannerError
from mission_planner.export.atomic import atomic_write_bytes, atomic_write_text

NAMES = {"dcastar-pso": "DCA*PSO", "pso": "PSO", "de": "DE", "qpso": "QPSO", "aiwpso": "AIWPSO",
         "psopc": "PSOPC", "cso": "CSO", "ccpso2": "CCPSO2", "dmspso": "DMS-PSO", "slpso": "SL-PSO"}
ORDER = ["de", "dcastar-pso", "pso", "qpso", "aiwpso", "psopc", "cso", "ccpso2", "dmspso", "slpso"]
CASE_ORDER = ["I", "II", "III", "IV", "V"]
TABLE_TITLES = {"1": "Table 1: DCA*PSO alone, m = 100, t_max = 100, c1 = c2 = 1.5, Nd = 6",
                "3": "Table 3: six algorithms, m = 100, t_max = 200 (case IV Nw = 7, case V Nw = 10)",
                "5": "Table 5: case III, Nw = 100, t_max = 100"}
ALPHA = 0.05
DOC_FIGURE_MAX_BYTES = 300_000
DEFAULT_DOCS_COMMAND = ("mission-planner bench --suite paper --runs 30 --jobs 2 --out bench-out/paper "
                        "--docs docs/benchmarks.md")
HUMAN_BEGIN = "<!-- human-written: begin (kept when the file is regenerated) -->"
HUMAN_END = "<!-- human-written: end -->"

# The paper's numbers (C. Huang 2021, Tables 1, 3, 5): min, mean, std, Gc, fGc (Gc mean), FR %.
PAPER_T1 = {
    ("I", 5): (1.4851, 1.6951, 0.5470, 1, 6, 96.67), ("I", 7): (1.5056, 1.6799, 0.1374, 1, 6, 100),
    ("I", 10): (1.5352, 1.6443, 0.0836, 1, 5, 100), ("I", 15): (1.5432, 1.7130, 0.1322, 5, 10, 100),
    ("I", 20): (1.5315, 1.6243, 0.0739, 5, 12, 100), ("I", 25): (1.6022, 2.0725, 0.9112, 9, 23, 93.33),
    ("II", 5): (2.2425, 3.3362, 1.2896, 4, 15, 70), ("II", 7): (1.6101, 2.2201, 0.4413, 3, 15, 96.67),
    ("II", 10): (1.6249, 1.8212, 0.1102, 2, 6, 100), ("II", 15): (1.5371, 1.7924, 0.2645, 5, 16, 100),
    ("II", 20): (1.5255, 1.7033, 0.6325, 4, 12, 96.67), ("II", 25): (1.5985, 1.9863, 1.0627, 4, 13, 90),
    ("III", 50): (1.4152, 1.4785, 0.0877, 4, 10, 100), ("III", 60): (1.3522, 1.3913, 0.0343, 4, 9, 100),
    ("III", 70): (1.4252, 1.4492, 0.0420, 5, 12, 100), ("III", 80): (1.3631, 1.7131, 0.9523, 5, 13, 90),
    ("III", 90): (1.3813, 1.8634, 0.9499, 5, 14, 90), ("III", 100): (1.3916, 1.7671, 0.9376, 7, 24, 90),
}
# Table 3: min, mean, std, Gc mean, FR %.
PAPER_T3 = {
    ("IV", "de"): (1.9914, 3.0480, 1.4419, 104, 83.33), ("IV", "dcastar-pso"): (1.7237, 1.8879, 0.6125, 11, 96.67),
    ("IV", "pso"): (1.8511, 5.3384, 3.9335, 115, 23.33), ("IV", "qpso"): (1.8593, 3.4639, 1.5880, 107, 63.33),
    ("IV", "aiwpso"): (1.8275, 5.3014, 2.0900, 67, 20), ("IV", "psopc"): (1.8308, 5.3840, 2.3791, 126, 23.33),
    ("V", "de"): (2.7575, 4.3976, 1.2025, 170, 26.67), ("V", "dcastar-pso"): (1.6928, 1.9400, 0.1022, 7, 100),
    ("V", "pso"): (2.2837, 4.6835, 1.3901, 138, 30), ("V", "qpso"): (1.8928, 4.9618, 1.1591, 87, 10),
    ("V", "aiwpso"): (1.8749, 3.9607, 1.8140, 55, 53.33), ("V", "psopc"): (1.8532, 3.3924, 1.6887, 109, 63.33),
}
# Table 5: min, mean, std, FR %.
PAPER_T5 = {"cso": (13.2990, 13.5231, 0.1422, 0), "ccpso2": (14.8774, 20.7542, 3.6629, 0),
            "dmspso": (28.2125, 29.2021, 1.4512, 0), "slpso": (23.9754, 25.6341, 0.7212, 0),
            "dcastar-pso": (1.3916, 1.7671, 0.9376, 90)}


@dataclass(frozen=True)
class Summary:
    """The paper's statistics of one configuration."""

    suite: str
    table: str
    case: str
    algorithm: str
    nw: int
    particles: int
    iterations: int
    divisions: int
    runs: int
    f_min: float
    f_mean: float
    f_std: float  # sample std (ddof = 1); NaN with one run
    gc_min: float  # NaN when no run became feasible
    gc_mean: float
    fr: float  # feasible runs / runs, percent
    runtime_mean_s: float
    evaluations_mean: float

    @property
    def config(self) -> tuple:
        return (self.suite, self.table, self.case, self.algorithm, self.nw, self.particles, self.iterations,
                self.divisions)


@dataclass(frozen=True)
class RankSum:
    """Wilcoxon rank-sum of DCA*PSO's final F against one baseline's on one table and case."""

    suite: str
    table: str
    case: str
    nw: int
    baseline: str
    n_dcastar: int
    n_baseline: int
    median_dcastar: float
    median_baseline: float
    statistic: float  # z; negative when DCA*PSO's F ranks lower (better)
    p_value: float

    @property
    def verdict(self) -> str:
        """'better' / 'worse' when p < 0.05 (DCA*PSO's F lower / higher), else 'no difference'."""
        if not self.p_value < ALPHA:
            return "no difference"
        return "better" if self.statistic < 0 else "worse"


def _config(row: dict[str, Any]) -> tuple:
    return (row["suite"], row["table"], row["case"], row["algorithm"], row["Nw"], row["particles"],
            row["iterations"], row["divisions"])


def _sort_key(cfg: tuple) -> tuple:
    suite, table, case, alg, nw, m, it, nd = cfg
    ci = CASE_ORDER.index(case) if case in CASE_ORDER else len(CASE_ORDER)
    ai = ORDER.index(alg) if alg in ORDER else len(ORDER)
    return (suite, table, ci, case, nw, ai, alg, m, it, nd)


def _case_key(suite: str, table: str, case: str, nw: int = 0) -> tuple:
    return (suite, table, CASE_ORDER.index(case) if case in CASE_ORDER else len(CASE_ORDER), case, nw)


def summarize(rows: Iterable[dict[str, Any]]) -> list[Summary]:
    """One Summary per configuration, in the paper's order (table, case, Nw, algorithm)."""
    groups: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        groups[_config(r)].append(r)
    out = []
    for cfg in sorted(groups, key=_sort_key):
        rs = groups[cfg]
        f = np.array([r["F"] for r in rs], dtype=float)
        gcs = np.array([r["gc"] for r in rs if r["gc"] is not None], dtype=float)
        out.append(Summary(*cfg, runs=len(rs), f_min=float(f.min()), f_mean=float(f.mean()),
                           f_std=float(f.std(ddof=1)) if len(f) > 1 else math.nan,
                           gc_min=float(gcs.min()) if len(gcs) else math.nan,
                           gc_mean=float(gcs.mean()) if len(gcs) else math.nan,
                           fr=100.0 * sum(bool(r["feasible"]) for r in rs) / len(rs),
                           runtime_mean_s=float(np.mean([r["runtime_s"] for r in rs])),
                           evaluations_mean=float(np.mean([r["evaluations"] for r in rs]))))
    return out


def rank_sums(rows: Iterable[dict[str, Any]]) -> list[RankSum]:
    """Wilcoxon rank-sum tests of DCA*PSO against every other algorithm on the same table, case and Nw."""
    from scipy.stats import ranksums

    by: dict[tuple, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        by[(r["suite"], r["table"], r["case"], r["Nw"])][r["algorithm"]].append(r["F"])
    out = []
    for (suite, table, case, nw), algs in sorted(by.items(), key=lambda kv: _case_key(*kv[0])):
        if DCASTAR not in algs:
            continue
        a = np.array(algs[DCASTAR])
        for alg in sorted(algs, key=lambda x: ORDER.index(x) if x in ORDER else len(ORDER)):
            if alg == DCASTAR:
                continue
            b = np.array(algs[alg])
            res = ranksums(a, b)
            out.append(RankSum(suite, table, case, nw, alg, len(a), len(b), float(np.median(a)), float(np.median(b)),
                               float(res.statistic), float(res.pvalue)))
    return out


# --------------------------------------------------------------------------------------------------
# Markdown.

def _f(x: float, nd: int = 4) -> str:
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def _gc(x: float) -> str:
    return "—" if not math.isfinite(x) else (f"{x:.0f}" if float(x).is_integer() else f"{x:.1f}")


def _p(p: float) -> str:
    if not math.isfinite(p):
        return "—"
    return f"{p:.2e}" if p < 1e-3 else f"{p:.3f}"


def _md_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def summary_table(summaries: Sequence[Summary]) -> list[str]:
    """Markdown rows of one paper table (the paper's columns plus runtime and evaluations)."""
    header = ["Case", "Method", "Nw", "m", "t_max", "Nd", "runs", "Min F", "Mean F", "Std F", "Gc min",
              "Gc mean", "FR %", "mean runtime s", "mean evaluations"]
    return _md_table(header, ([s.case, NAMES.get(s.algorithm, s.algorithm), str(s.nw), str(s.particles),
                               str(s.iterations), str(s.divisions), str(s.runs), _f(s.f_min), _f(s.f_mean),
                               _f(s.f_std), _gc(s.gc_min), _gc(s.gc_mean), f"{s.fr:.2f}",
                               _f(s.runtime_mean_s, 2), f"{s.evaluations_mean:.0f}"] for s in summaries))


def ranksum_table(tests: Sequence[RankSum]) -> list[str]:
    """Markdown rows of the Wilcoxon rank-sum tests."""
    header = ["Table", "Case", "Nw", "Baseline", "runs (DCA*PSO / baseline)", "median F DCA*PSO",
              "median F baseline", "z", "p", f"DCA*PSO at α = {ALPHA}"]
    return _md_table(header, ([t.table, t.case, str(t.nw), NAMES.get(t.baseline, t.baseline),
                               f"{t.n_dcastar} / {t.n_baseline}", _f(t.median_dcastar), _f(t.median_baseline),
                               f"{t.statistic:.3f}", _p(t.p_value), t.verdict] for t in tests))


VIOLATIONS = ("collision", "turn", "slope", "threat")


def violations(rows: Iterable[dict[str, Any]]) -> list[tuple[tuple, int, dict[str, int]]]:
    """Per configuration with infeasible runs: (config, infeasible runs, {term: runs with that term > 0,
    "threat only": runs whose one violation is J_threat > 0})."""
    groups: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        if not r["feasible"]:
            groups[_config(r)].append(r)
    out = []
    for cfg in sorted(groups, key=_sort_key):
        rs = groups[cfg]
        counts = {t: sum(r[t] > 0 for r in rs) for t in VIOLATIONS}
        counts["threat only"] = sum(r["threat"] > 0 and not any(r[t] > 0 for t in VIOLATIONS[:3]) for r in rs)
        out.append((cfg, len(rs), counts))
    return out


def violations_table(rows: Sequence[dict[str, Any]]) -> list[str]:
    """Markdown: why the infeasible runs are infeasible (runs with each violated condition)."""
    header = ["Table", "Case", "Method", "Nw", "infeasible runs", "collision", "turn", "slope", "threat (J_threat > 0)",
              "threat only"]
    return _md_table(header, ([cfg[1], cfg[2], NAMES.get(cfg[3], cfg[3]), str(cfg[4]), str(n)]
                              + [str(c[t]) for t in VIOLATIONS + ("threat only",)]
                              for cfg, n, c in violations(rows)))


def tables_markdown(rows: Sequence[dict[str, Any]], title: str = "Benchmark tables") -> str:
    """tables.md: one section per paper table (per suite), then the Wilcoxon rank-sum tests."""
    summaries = summarize(rows)
    tests = rank_sums(rows)
    lines = [f"# {title}", "",
             "F: final gbest cost; Std: sample standard deviation (ddof = 1); Gc: first iteration whose gbest "
             "was feasible (0 = initial swarm), min and mean over the runs that found one (— when none did); "
             "FR: feasible runs / runs.", "", PROBLEM_STATEMENT, ""]
    for suite in sorted({s.suite for s in summaries}):
        for table in sorted({s.table for s in summaries if s.suite == suite}):
            sel = [s for s in summaries if s.suite == suite and s.table == table]
            lines += [f"## {TABLE_TITLES.get(table, 'Table ' + table)} (suite {suite})", ""]
            lines += summary_table(sel) + [""]
    lines += ["## Wilcoxon rank-sum tests: DCA*PSO vs each baseline (final F, two-sided)", ""]
    if tests:
        lines += ranksum_table(tests)
        lines += ["", "z < 0: DCA*PSO's F ranks lower (better). 'better'/'worse' when p < "
                  f"{ALPHA}, else 'no difference'.", ""]
    else:
        lines += ["(no case with DCA*PSO and a baseline)", ""]
    lines += ["## Infeasible runs: which conditions they violate", ""]
    lines += (violations_table(rows) if any(not r["feasible"] for r in rows) else ["(every run was feasible)"])
    lines.append("")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------------
# Figures.

def _label(table: str, algorithm: str, nw: int, multi_alg: bool) -> str:
    return NAMES.get(algorithm, algorithm) if multi_alg else f"Nw = {nw}"


def _groups(rows: Sequence[dict[str, Any]]) -> dict[tuple[str, str, str], list[dict[str, Any]]]:
    g: dict[tuple[str, str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        g[(r["suite"], r["table"], r["case"])].append(r)
    return dict(sorted(g.items(), key=lambda kv: _case_key(*kv[0])))


def _best(rs: list[dict[str, Any]]) -> dict[str, Any]:
    """The run shown as a configuration's route: the lowest F, feasible runs first."""
    return min(rs, key=lambda r: (not r["feasible"], r["F"]))


def make_figures(rows: Sequence[dict[str, Any]], runs: dict[Key, dict[str, Any]], out_dir: str | os.PathLike[str],
                 examples_dir: str | os.PathLike[str] = EXAMPLES_DIR) -> list[Path]:
    """Per table and case: mean convergence curves (Figs. 6a, 9a, 10a, 11) and the best route of each
    configuration over the terrain with the threat spheres, contour and 3-D (Figs. 6b–c, 9b–c)."""
    from mission_planner.bench.suite import _scenario
    from mission_planner.plots import mean_convergence_figure, routes_views_figure

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    for (suite, table, case), rs in _groups(rows).items():
        multi_alg = len({r["algorithm"] for r in rs}) > 1
        by_cfg: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
        for r in rs:
            by_cfg[_config(r)].append(r)
        curves: dict[str, np.ndarray] = {}
        routes: dict[str, np.ndarray] = {}
        for cfg in sorted(by_cfg, key=_sort_key):
            crs = by_cfg[cfg]
            label = _label(table, cfg[3], cfg[4], multi_alg)
            hist = [runs[row_key(r)]["history"] for r in crs if row_key(r) in runs]
            if hist:
                n = min(len(h) for h in hist)
                curves[label] = np.mean([h[:n] for h in hist], axis=0)
            best = runs.get(row_key(_best(crs)))
            if best is not None:
                routes[f"{label} (F = {_best(crs)['F']:.3f}{'' if _best(crs)['feasible'] else ', infeasible'})"] = (
                    np.asarray(best["route_lla"], dtype=float))
        stem = f"{suite}_table{table}_case{case}"
        tag = f"Table {table}, case {case}"
        if curves:
            paths.append(mean_convergence_figure(curves, out_dir / f"{stem}_convergence.png",
                                                 title=f"{tag}: mean convergence over runs"))
        if routes:
            scenario = _scenario(str(Path(examples_dir).resolve()), case)
            paths.append(routes_views_figure(scenario, routes, out_dir / f"{stem}_routes.png",
                                             title=f"{tag}: best route of each configuration"))
    return paths


# --------------------------------------------------------------------------------------------------
# The report of one output directory.

def _selected_rows(out_dir: Path, keys, purpose: str) -> list[dict]:
    """The rows of out_dir/results.csv (only those whose key is in `keys`, if given); an error when none."""
    rows = read_results(out_dir / RESULTS_CSV)
    if keys is not None:
        wanted = set(keys)
        rows = [r for r in rows if row_key(r) in wanted]
    if not rows:
        raise MissionPlannerError(f"{out_dir / RESULTS_CSV}: no results {purpose}")
    return rows


def write_report(out_dir: str | os.PathLike[str], keys: Iterable[Key] | None = None,
                 examples_dir: str | os.PathLike[str] = EXAMPLES_DIR, figures: bool = True) -> dict[str, Any]:
    """Write out_dir/tables.md and the figures (out_dir/figures/) from results.csv and runs.jsonl.

    `keys` restricts the report to those runs (default: every row of results.csv).
    """
    out_dir = Path(out_dir)
    rows = _selected_rows(out_dir, keys, "to report")
    t0 = time.perf_counter()
    tables = out_dir / "tables.md"
    atomic_write_text(tables, tables_markdown(rows))
    figs = make_figures(rows, read_runs(out_dir / RUNS_JSONL), out_dir / "figures", examples_dir) if figures else []
    return {"rows": rows, "tables": tables, "figures": figs, "report_s": time.perf_counter() - t0}


# --------------------------------------------------------------------------------------------------
# docs/benchmarks.md.

def _rng(vals: Sequence[float], nd: int = 2) -> str:
    vals = [v for v in vals if math.isfinite(v)]
    return "—" if not vals else f"{min(vals):.{nd}f}–{max(vals):.{nd}f}"


def side_by_side(summaries: Sequence[Summary]) -> list[str]:
    """Markdown: our statistics beside the paper's for every configuration the paper reports."""
    lines: list[str] = []
    t1 = [s for s in summaries if s.table == "1" and (s.case, s.nw) in PAPER_T1]
    if t1:
        lines += ["### Table 1 (DCA*PSO): ours | paper", ""]
        lines += _md_table(["Case", "Nw", "Min F", "Mean F", "Std F", "Gc min", "Gc mean", "FR %"],
                           ([s.case, str(s.nw)] + [f"{_f(o)} \\| {_f(p)}" for o, p in
                                                   zip((s.f_min, s.f_mean, s.f_std),
                                                       PAPER_T1[(s.case, s.nw)][:3], strict=True)]
                            + [f"{_gc(s.gc_min)} \\| {PAPER_T1[(s.case, s.nw)][3]}",
                               f"{_gc(s.gc_mean)} \\| {PAPER_T1[(s.case, s.nw)][4]}",
                               f"{s.fr:.2f} \\| {PAPER_T1[(s.case, s.nw)][5]}"] for s in t1))
        lines.append("")
    t3 = [s for s in summaries if s.table == "3" and (s.case, s.algorithm) in PAPER_T3]
    if t3:
        lines += ["### Table 3: ours | paper", ""]
        lines += _md_table(["Case", "Method", "Min F", "Mean F", "Std F", "Gc mean", "FR %"],
                           ([s.case, NAMES[s.algorithm]] + [f"{_f(o)} \\| {_f(p)}" for o, p in
                                                            zip((s.f_min, s.f_mean, s.f_std),
                                                                PAPER_T3[(s.case, s.algorithm)][:3], strict=True)]
                            + [f"{_gc(s.gc_mean)} \\| {PAPER_T3[(s.case, s.algorithm)][3]}",
                               f"{s.fr:.2f} \\| {PAPER_T3[(s.case, s.algorithm)][4]}"] for s in t3))
        lines.append("")
    t5 = [s for s in summaries if s.table == "5" and s.algorithm in PAPER_T5]
    if t5:
        lines += ["### Table 5 (case III, Nw = 100): ours | paper", ""]
        lines += _md_table(["Method", "m", "Nd", "Min F", "Mean F", "Std F", "FR %"],
                           ([NAMES[s.algorithm], str(s.particles), str(s.divisions)]
                            + [f"{_f(o)} \\| {_f(p)}" for o, p in zip((s.f_min, s.f_mean, s.f_std),
                                                                       PAPER_T5[s.algorithm][:3], strict=True)]
                            + [f"{s.fr:.2f} \\| {PAPER_T5[s.algorithm][3]}"] for s in t5))
        lines.append("")
    return lines


def reading(summaries: Sequence[Summary], tests: Sequence[RankSum], rows: Sequence[dict[str, Any]] = ()) -> list[str]:
    """The part of the reading that follows from the numbers (regenerated with them)."""
    out: list[str] = []
    for case in ("I", "II", "III"):
        sel = [s for s in summaries if s.table == "1" and s.case == case]
        if not sel:
            continue
        paper = [v for (c, _), v in PAPER_T1.items() if c == case]
        worst = min(sel, key=lambda s: s.fr)
        out.append(f"- Table 1, case {case}: mean F {_rng([s.f_mean for s in sel])} over Nw = "
                   f"{', '.join(str(s.nw) for s in sel)} (paper {_rng([p[1] for p in paper])}); FR "
                   f"{_rng([s.fr for s in sel], 0)} % (paper {_rng([p[5] for p in paper], 0)} %); lowest FR at "
                   f"Nw = {worst.nw}. Gc mean {_rng([s.gc_mean for s in sel], 1)} (paper "
                   f"{_rng([p[4] for p in paper], 0)}).")
    viol = violations(rows)
    n_inf = sum(n for _, n, _ in viol)
    if n_inf:
        only = sum(c["threat only"] for _, _, c in viol)
        pe = sum(n - c["threat only"] for _, n, c in viol)
        out.append(f"- Of the {n_inf} infeasible runs, {only} violate only the threat condition (their F carries no "
                   f"penalty constant) and {pe} have a collision, turn or slope penalty.")
    for table, case in (("3", "IV"), ("3", "V"), ("5", "III")):
        sel = [s for s in summaries if s.table == table and s.case == case]
        if len(sel) < 2:
            continue
        by_mean = sorted(sel, key=lambda s: s.f_mean)
        by_fr = sorted(sel, key=lambda s: -s.fr)
        dca = next((s for s in sel if s.algorithm == DCASTAR), None)
        ts = [t for t in tests if t.table == table and t.case == case]
        better = [NAMES.get(t.baseline, t.baseline) for t in ts if t.verdict == "better"]
        worse = [NAMES.get(t.baseline, t.baseline) for t in ts if t.verdict == "worse"]
        same = [NAMES.get(t.baseline, t.baseline) for t in ts if t.verdict == "no difference"]
        text = (f"- Table {table}, case {case}: by mean F "
                + " < ".join(f"{NAMES.get(s.algorithm, s.algorithm)} {s.f_mean:.3f}" for s in by_mean)
                + "; by FR " + ", ".join(f"{NAMES.get(s.algorithm, s.algorithm)} {s.fr:.0f} %" for s in by_fr) + ".")
        if dca is not None and ts:
            text += (f" Rank-sum: DCA*PSO significantly lower F than {len(better)} of {len(ts)} baselines"
                     + (f" ({', '.join(better)})" if better else "")
                     + (f"; higher than {', '.join(worse)}" if worse else "")
                     + (f"; no significant difference from {', '.join(same)}" if same else "") + ".")
        if table == "5":
            feas = [NAMES.get(s.algorithm, s.algorithm) for s in sel if s.fr > 0]
            text += (" Algorithms with any feasible run: " + (", ".join(feas) if feas else "none")
                     + " (paper: DCA*PSO only).")
        out.append(text)
    return out


PAPER_FIGURES = {("1", "I"): "6", ("3", "IV"): "9", ("3", "V"): "10", ("5", "III"): "11"}
_FIG_RE = re.compile(r"^(?P<suite>.+)_table(?P<table>\w+)_case(?P<case>[IVX]+)_(?P<kind>convergence|routes)$")


def _figure_order(path: Path) -> tuple:
    m = _FIG_RE.match(path.stem)
    if not m:
        return ("~", path.stem)
    return (m["suite"],) + _case_key("", m["table"], m["case"])[1:] + (m["kind"] != "convergence",)


def _figure_caption(stem: str) -> str:
    m = _FIG_RE.match(stem)
    if not m:
        return stem
    what = "mean convergence" if m["kind"] == "convergence" else "best routes, contour map and 3-D view"
    fig = PAPER_FIGURES.get((m["table"], m["case"]))
    ref = ""
    if fig == "11":  # the paper shows only convergence curves for Table 5
        ref = " (cf. paper Fig. 11)" if m["kind"] == "convergence" else ""
    elif fig:
        ref = f" (cf. paper Fig. {fig}a)" if m["kind"] == "convergence" else f" (cf. paper Figs. {fig}b–c)"
    return f"Table {m['table']}, case {m['case']}: {what}{ref}"


def _fit_for_docs(src: Path, dst: Path, max_bytes: int = DOC_FIGURE_MAX_BYTES) -> Path:
    """Copy a PNG into the docs, re-encoded with a palette (and shrunk if needed) to stay under max_bytes."""
    import io

    from PIL import Image

    dst.parent.mkdir(parents=True, exist_ok=True)
    data = src.read_bytes()
    if len(data) <= max_bytes:
        atomic_write_bytes(dst, data)
        return dst
    img = Image.open(src).convert("RGB")
    scale = 1.0
    while True:
        im = img if scale == 1.0 else img.resize((int(img.width * scale), int(img.height * scale)), Image.LANCZOS)
        buf = io.BytesIO()
        im.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(buf, format="PNG", optimize=True)
        if buf.tell() <= max_bytes or scale < 0.3:
            atomic_write_bytes(dst, buf.getvalue())
            return dst
        scale *= 0.8


def _code_text(session: dict[str, Any]) -> str:
    text = f"commit {session.get('commit') or '?'}"
    changed = session.get("uncommitted") or []
    if changed:
        text += " with uncommitted changes to " + ", ".join(f"`{c}`" for c in changed)
    return text


def _human_section(existing: str) -> str:
    m = re.search(re.escape(HUMAN_BEGIN) + r"\n(.*?)" + re.escape(HUMAN_END), existing, flags=re.S)
    if m:
        return m.group(1)
    return "(Write the reading of these numbers here; it is kept when the file is regenerated.)\n"


def write_docs(out_dir: str | os.PathLike[str], docs_path: str | os.PathLike[str],
               keys: Iterable[Key] | None = None, command: str = "") -> Path:
    """docs/benchmarks.md from a sweep's output directory (figures copied into docs/benchmarks/).

    Everything but the section between the human-written markers is generated; that section is kept.
    """
    import json

    out_dir = Path(out_dir)
    docs_path = Path(docs_path)
    rows = _selected_rows(out_dir, keys, f"for {docs_path}")
    summaries = summarize(rows)
    tests = rank_sums(rows)
    sweep: dict[str, Any] = {}
    if (out_dir / SWEEP_JSON).exists():
        sweep = json.loads((out_dir / SWEEP_JSON).read_text())
    existing = docs_path.read_text() if docs_path.exists() else ""
    fig_dir = docs_path.parent / docs_path.stem
    figs = sorted((out_dir / "figures").glob("*.png"))
    copied = [_fit_for_docs(f, fig_dir / f.name) for f in figs]

    suites = sorted({r["suite"] for r in rows})
    cpu_s = sum(r["runtime_s"] for r in rows)
    sessions = [x for x in sweep.get("sessions", []) if x.get("done")]  # a rerun that found all done adds none
    last = sessions[-1] if sessions else {}
    lines = ["# Benchmarks: the paper's Tables 1, 3 and 5 on real terrain", "",
             "<!-- Generated by `mission_planner.bench.report.write_docs` (`mission-planner bench ... --docs "
             f"{docs_path.as_posix()}`); edit only the human-written section below. -->", "",
             f"Reproduce: `{command or DEFAULT_DOCS_COMMAND}` (an interrupted sweep resumes where it stopped; "
             "`--executor dask --scheduler tcp://HOST:8786` sends the runs to a Dask cluster whose workers have "
             "`mission_planner` installed and this checkout, with `examples/` and `../shared/dems`, at the same "
             "path).", "",
             "## The sweep", "",
             f"- Suite {', '.join(suites)}: {len(rows)} runs in {len(summaries)} configurations; run k of a "
             "configuration uses seed k.",
             f"- Wall time of the sweep: **{sweep.get('wall_s', float('nan')):.0f} s** "
             f"({sweep.get('wall_s', float('nan')) / 60:.1f} min) with {last.get('workers', '?')} "
             f"{last.get('executor', 'local')} worker(s) on {sweep.get('cpus', '?')} CPU(s) "
             f"({sweep.get('machine', '')}, Python {sweep.get('python', '?')}, {_code_text(last)}); "
             f"summed run time {cpu_s:.0f} s; {len(sessions)} session(s), finished {last.get('finished_at', '?')}.",
             "- Timing is noisy: other engineers' work was running on the same two cores during the sweep, so "
             "runtimes and the wall time are upper bounds for an idle machine, and the per-algorithm runtimes "
             "are comparable only roughly.",
             f"- Algorithms in the registry at the time: {', '.join(sweep.get('algorithms', [])) or '?'}.", "",
             "Statistics: min, mean and sample std (ddof = 1) of the final F; Gc = first iteration whose gbest "
             "was feasible (0 = the initial swarm; the paper appears to count from 1), min and mean over the runs "
             "that found one; FR = feasible runs / runs. Wilcoxon rank-sum: `scipy.stats.ranksums`, two-sided.", ""]
    for suite in suites:
        for table in sorted({s.table for s in summaries if s.suite == suite}):
            sel = [s for s in summaries if s.suite == suite and s.table == table]
            lines += [f"## {TABLE_TITLES.get(table, 'Table ' + table)}", ""] + summary_table(sel) + [""]
    lines += ["## Wilcoxon rank-sum: DCA*PSO vs each baseline", ""]
    lines += (ranksum_table(tests) if tests else ["(none)"]) + [""]
    lines += ["## Infeasible runs: which conditions they violate", "",
              "A run is feasible when its best route has no collision, turn or slope penalty and J_threat = 0 "
              "(SPEC §3). Collision, turn and slope add the penalty constant Pe to F; entering a threat sphere "
              "only adds J_threat, so a run can end with a low F and still be infeasible.", ""]
    lines += (violations_table(rows) if any(not r["feasible"] for r in rows) else ["(every run was feasible)"])
    lines.append("")
    lines += ["## Side by side with the paper (C. Huang 2021)", "",
              "Each cell: ours \\| paper. The paper's terrain and threat layouts are not published; ours are the "
              "`examples/paper_case_*.toml` scenarios on real DEMs with the paper's threat counts and map scale.",
              ""]
    lines += side_by_side(summaries)
    lines += ["## Figures", "",
              "Mean gbest F over the 30 runs per iteration (log scale), and the best run's route of each "
              "configuration (lowest F, feasible runs first) on the contour map and in 3-D with the threat "
              "spheres.", ""]
    for p in sorted(copied, key=_figure_order):
        rel = p.relative_to(docs_path.parent).as_posix()
        lines += [f"### {_figure_caption(p.stem)}", "", f"![{p.stem}]({rel})", ""]
    lines += ["## Reading", "", "### From the numbers (generated)", ""]
    lines += reading(summaries, tests, rows) + [""]
    lines += ["### Why the numbers differ from the paper's (generated, fixed text)", "",
              "- Terrain and threats: the paper's maps are not published. Ours are real DEMs (Big Tujunga, "
              "White Mountains, São Tomé) with threat layouts drawn at random to the paper's counts and scale, so "
              "absolute F values, which are normalised by the straight-line distance and the space's altitude "
              "range, are not expected to match; orderings between algorithms are the comparable part.",
              "- Iterations for Table 5 are 100 (as Table 1 for case III; the paper's Fig. 11 runs to 100).",
              "- Gc here counts the initial swarm as iteration 0.",
              "- The paper's Table 5 DCA*PSO row repeats its Table 1 case III Nw = 100 row; ours is its own run "
              "with Table 4's m = 200 and Nd = 5, and every Table 5 algorithm gets that same problem (Nd = 5) so "
              "that their F values compare.",
              "- Seeds: run k uses seed k (NumPy PCG64); the paper's seeds are unknown.",
              "- Work per iteration differs between algorithms (see the evaluations column: CCPSO2 evaluates "
              "every sub-component's candidates), as in the paper, which compares at equal iterations.",
              "- Parameters where the paper is silent (velocity clamps, initialisation, the dynamic group "
              "rule's details) are the choices documented in each optimizer's module.", "",
              "### Human reading", "", HUMAN_BEGIN, _human_section(existing).rstrip("\n"), HUMAN_END, ""]
    docs_path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(docs_path, "\n".join(lines))
    return docs_path
