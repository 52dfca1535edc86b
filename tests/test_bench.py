"""`mission-planner bench`: suite definitions, results.csv streaming and resume, tables and Wilcoxon tests
from known rows, the CLI on the quick suite, and the Dask executor against the local one."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.stats import ranksums

from mission_planner.bench import report as rep
from mission_planner.bench.suite import (
    COLUMNS,
    KEY_COLUMNS,
    TERMS,
    ResultWriter,
    read_results,
    row_key,
    run_sweep,
    suite_configs,
    suite_runs,
)
from mission_planner.cli import main
from mission_planner.errors import MissionPlannerError
from mission_planner.optimizers import REGISTRY
from tests.conftest import require_shared

ALL = ["dcastar-pso", "pso", "de", "qpso", "aiwpso", "psopc", "cso", "ccpso2", "dmspso", "slpso"]
QUICK_ITER = 8


def _needs_dems() -> None:
    for name in ("bigtujunga_srtm30m_utm11_topotoolbox.tif", "N44W072.hgt"):
        require_shared(f"dems/{name}")


def _row(**kw) -> dict:
    row = {"suite": "paper", "table": "3", "case": "IV", "algorithm": "dcastar-pso", "Nw": 7, "particles": 100,
           "iterations": 200, "divisions": 6, "seed": 0, "F": 1.0, **{t: 0.1 for t in TERMS}, "feasible": True,
           "gc": 3, "evaluations": 1000, "runtime_s": 0.5}
    row.update(kw)
    return row


def _outcome(row: dict) -> dict:
    return {"row": row, "history": [row["F"] + 1.0, row["F"]], "route_lla": [[0.0, 0.0, 0.0], [0.1, 0.1, 10.0]]}


def _write(out: Path, rows: list[dict]) -> None:
    with ResultWriter(out) as w:
        for r in rows:
            w.add(_outcome(r))


# ------------------------------------------------------------------------------------------------ suites

def test_paper_suite_has_the_papers_configurations():
    cfgs = suite_configs("paper", algorithms=ALL)
    t1 = [c for c in cfgs if c.table == "1"]
    assert len(t1) == 18 and {c.algorithm for c in t1} == {"dcastar-pso"}
    assert all((c.particles, c.iterations, c.divisions) == (100, 100, 6) for c in t1)
    assert all(c.params["c1"] == c.params["c2"] == 1.5 for c in t1)
    assert sorted(c.nw for c in t1 if c.case == "I") == [5, 7, 10, 15, 20, 25]
    assert sorted(c.nw for c in t1 if c.case == "II") == [5, 7, 10, 15, 20, 25]
    assert sorted(c.nw for c in t1 if c.case == "III") == [50, 60, 70, 80, 90, 100]
    t3 = [c for c in cfgs if c.table == "3"]
    assert len(t3) == 12 and all((c.particles, c.iterations) == (100, 200) for c in t3)
    assert {c.case: c.nw for c in t3} == {"IV": 7, "V": 10}
    assert {c.algorithm for c in t3} == {"de", "pso", "qpso", "aiwpso", "psopc", "dcastar-pso"}
    t5 = {c.algorithm: c for c in cfgs if c.table == "5"}
    assert {a: (c.particles, c.divisions) for a, c in t5.items()} == {
        "cso": (200, 5), "ccpso2": (200, 5), "dmspso": (60, 5), "slpso": (100, 5), "dcastar-pso": (200, 5)}
    assert all(c.case == "III" and c.nw == 100 and c.iterations == 100 for c in t5.values())
    runs = suite_runs("paper", 30, algorithms=ALL)
    assert len(runs) == 35 * 30
    assert len({r.key for r in runs}) == len(runs)
    assert sorted({r.seed for r in runs}) == list(range(30))


def test_suites_use_what_the_registry_holds():
    only = suite_configs("paper", algorithms=["dcastar-pso"])
    assert len(only) == 18 + 2 + 1
    assert {c.algorithm for c in suite_configs("paper")} <= set(REGISTRY)
    capped = suite_configs("quick", algorithms=ALL, max_iterations=5)
    assert capped and all(c.iterations <= 5 for c in capped)
    with pytest.raises(MissionPlannerError, match="unknown suite"):
        suite_configs("nope")
    with pytest.raises(MissionPlannerError, match="--runs"):
        suite_runs("quick", 0)


# ------------------------------------------------------------------------------------------------ tables

def _known_rows() -> list[dict]:
    dca_f, pso_f = [1.0, 2.0, 3.0, 10.0], [4.0, 5.0, 6.0, 7.0]
    rows = [_row(seed=k, F=f, feasible=k < 3, gc=[3, 5, 10, None][k]) for k, f in enumerate(dca_f)]
    rows += [_row(algorithm="pso", seed=k, F=f, feasible=k == 1, gc=50 if k == 1 else None, evaluations=2000)
             for k, f in enumerate(pso_f)]
    rows.append(_row(table="1", case="I", Nw=5, iterations=100, F=1.5, gc=0))  # one run: std undefined
    return rows


def test_statistics_and_tables_from_known_rows(tmp_path):
    _write(tmp_path, _known_rows())
    rows = read_results(tmp_path / "results.csv")
    assert rows == _known_rows()  # the CSV round-trips exactly (floats by repr, gc None as empty)
    s = {(x.table, x.algorithm): x for x in rep.summarize(rows)}
    dca, pso = s[("3", "dcastar-pso")], s[("3", "pso")]
    assert (dca.runs, dca.f_min, dca.f_mean) == (4, 1.0, 4.0)
    assert dca.f_std == pytest.approx(np.std([1, 2, 3, 10], ddof=1))
    assert (dca.gc_min, dca.gc_mean, dca.fr) == (3, 6, 75.0)
    assert (pso.f_min, pso.f_mean, pso.gc_min, pso.gc_mean, pso.fr) == (4.0, 5.5, 50, 50, 25.0)
    assert pso.evaluations_mean == 2000
    assert math.isnan(s[("1", "dcastar-pso")].f_std)
    (test,) = rep.rank_sums(rows)
    ref = ranksums([1.0, 2.0, 3.0, 10.0], [4.0, 5.0, 6.0, 7.0])
    assert (test.table, test.case, test.baseline) == ("3", "IV", "pso")
    assert test.statistic == pytest.approx(ref.statistic) and test.p_value == pytest.approx(ref.pvalue)
    assert test.verdict == "no difference"  # 3 of 4 lower, one far higher: p ≈ 0.25
    md = rep.tables_markdown(rows)
    std = f"{np.std([1, 2, 3, 10], ddof=1):.4f}"
    assert f"| IV | DCA*PSO | 7 | 100 | 200 | 6 | 4 | 1.0000 | 4.0000 | {std} | 3 | 6 | 75.00 | 0.50 | 1000 |" in md
    assert "| IV | PSO | 7 | 100 | 200 | 6 | 4 | 4.0000 | 5.5000 |" in md
    assert "| I | DCA*PSO | 5 | 100 | 100 | 6 | 1 | 1.5000 | 1.5000 | — | 0 | 0 | 100.00 |" in md
    assert (f"| 3 | IV | 7 | PSO | 4 / 4 | 2.5000 | 5.5000 | {ref.statistic:.3f} | {ref.pvalue:.3f} | "
            "no difference |") in md
    assert md.index("Table 1") < md.index("Table 3") < md.index("Wilcoxon")
    # Infeasible runs by violated condition (every term of the hand-made rows is 0.1 > 0).
    assert "| 3 | IV | DCA*PSO | 7 | 1 | 1 | 1 | 1 | 1 | 0 |" in md
    assert "| 3 | IV | PSO | 7 | 3 | 3 | 3 | 3 | 3 | 0 |" in md
    # The docs page puts ours beside the paper's Table 3 numbers.
    page = rep.write_docs(tmp_path, tmp_path / "docs" / "benchmarks.md").read_text()
    assert "| IV | DCA*PSO | 1.0000 \\| 1.7237 | 4.0000 \\| 1.8879 |" in page
    assert "| IV | PSO | 4.0000 \\| 1.8511 | 5.5000 \\| 5.3384 |" in page
    assert ("| I | 5 | 1.5000 \\| 1.4851 | 1.5000 \\| 1.6951 | — \\| 0.5470 | 0 \\| 1 | 0 \\| 6 | "
            "100.00 \\| 96.67 |") in page


def test_ranksum_verdicts():
    rows = [_row(seed=k, F=1.0 + 0.01 * k) for k in range(10)]
    rows += [_row(algorithm="de", seed=k, F=2.0 + 0.01 * k) for k in range(10)]
    rows += [_row(algorithm="qpso", seed=k, F=0.5 + 0.01 * k) for k in range(10)]
    verdicts = {t.baseline: t.verdict for t in rep.rank_sums(rows)}
    assert verdicts == {"de": "better", "qpso": "worse"}


# ------------------------------------------------------------------------------------------------ CSV

def test_truncated_last_line_is_tolerated_and_repaired(tmp_path):
    rows = [_row(seed=k, F=1.0 + k) for k in range(3)]
    _write(tmp_path, rows)
    path = tmp_path / "results.csv"
    data = path.read_bytes()
    path.write_bytes(data[:-15])  # killed mid-write
    assert read_results(path) == rows[:2]
    with ResultWriter(tmp_path) as w:
        assert w.done == {row_key(r) for r in rows[:2]}
        w.add(_outcome(rows[2]))
    assert read_results(path) == rows
    assert path.read_text().count("\n") == 4
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:2] + ["garbage,row"] + lines[2:]) + "\n")
    with pytest.raises(MissionPlannerError, match=r"results.csv:3: unreadable"):
        read_results(path)
    path.write_text("a,b,c\n1,2,3\n")
    with pytest.raises(MissionPlannerError, match="not a results file"):
        read_results(path)


# ------------------------------------------------------------------------------------------------ quick suite

@pytest.fixture(scope="module")
def quick_out(tmp_path_factory):
    """The quick suite through the CLI (2 runs, iterations capped), report and docs page included."""
    _needs_dems()
    out = tmp_path_factory.mktemp("bench") / "quick"
    docs = out.parent / "docs" / "benchmarks.md"
    args = ["bench", "--suite", "quick", "--runs", "2", "--jobs", "1", "--out", str(out), "--no-progress",
            "--max-iterations", str(QUICK_ITER), "--docs", str(docs)]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 0, res.output
    return out, docs, args


def test_quick_suite_results_csv(quick_out):
    out, _, _ = quick_out
    specs = suite_runs("quick", 2, max_iterations=QUICK_ITER)
    with open(out / "results.csv", newline="") as fh:
        reader = csv.reader(fh)
        assert tuple(next(reader)) == COLUMNS
        raw = list(reader)
    assert len(raw) == len(specs) == 12
    rows = read_results(out / "results.csv")
    assert sorted(row_key(r) for r in rows) == sorted(s.key for s in specs)
    for r in rows:
        assert r["iterations"] <= QUICK_ITER and r["evaluations"] > 0 and r["F"] > 0
        assert r["F"] == pytest.approx(sum(r[t] for t in TERMS), rel=1e-9, abs=1e-9)
        assert (r["gc"] is not None) == r["feasible"]
    runs = rep.read_runs(out / "runs.jsonl")
    assert set(runs) == {row_key(r) for r in rows}
    k = row_key(rows[0])
    assert len(runs[k]["history"]) == rows[0]["iterations"] + 1
    assert runs[k]["history"][-1] == pytest.approx(rows[0]["F"])
    assert len(runs[k]["route_lla"]) == rows[0]["Nw"] + 2


def test_quick_suite_report_and_docs(quick_out):
    out, docs, _ = quick_out
    md = (out / "tables.md").read_text()
    assert "Table 1" in md and "Table 3" in md and "Table 5" in md and "Wilcoxon" in md
    figs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert figs == sorted(f"quick_table{t}_case{c}_{kind}.png" for t, c in (("1", "I"), ("3", "IV"), ("5", "III"))
                          for kind in ("convergence", "routes"))
    sweep = json.loads((out / "sweep.json").read_text())
    assert sweep["sessions"][0]["done"] == 12 and "commit" in sweep["sessions"][0]
    assert sweep["wall_s"] == pytest.approx(sweep["sessions"][0]["wall_s"])
    page = docs.read_text()
    assert "Wall time of the sweep" in page and "Side by side with the paper" in page
    assert rep.HUMAN_BEGIN in page and rep.HUMAN_END in page
    shown = list((docs.parent / "benchmarks").glob("*.png"))
    assert len(shown) == 6 and all(p.stat().st_size < rep.DOC_FIGURE_MAX_BYTES for p in shown)
    # The human-written section survives regeneration.
    docs.write_text(page.replace(rep.HUMAN_BEGIN + "\n", rep.HUMAN_BEGIN + "\nOur reading, by hand.\n"))
    rep.write_docs(out, docs)
    assert "Our reading, by hand." in docs.read_text()


def test_rerun_skips_finished_runs_and_extends_seeds(quick_out):
    out, docs, args = quick_out
    before = (out / "results.csv").read_text()
    res = CliRunner().invoke(main, args[:-2] + ["--no-report"])
    assert res.exit_code == 0, res.output
    assert "12 runs (12 already" in res.output and "0 run(s)" in res.output
    assert (out / "results.csv").read_text() == before
    more = [a if a != "2" else "3" for a in args[:-2]] + ["--no-report"]
    res = CliRunner().invoke(main, more)
    assert res.exit_code == 0, res.output
    rows = read_results(out / "results.csv")
    assert len(rows) == 18 and (out / "results.csv").read_text().startswith(before)
    assert sorted(r["seed"] for r in rows[12:]) == [2] * 6


def test_interrupted_sweep_resumes_without_redoing_runs(tmp_path):
    _needs_dems()
    specs = [s for s in suite_runs("quick", 2, max_iterations=5) if s.config.case != "III"]

    def stop_after_three(done, todo, row):
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(specs, tmp_path, progress=stop_after_three)
    first = read_results(tmp_path / "results.csv")
    assert len(first) == 3
    # Killed while writing the next row: a truncated last line.
    with open(tmp_path / "results.csv", "a") as fh:
        fh.write("paper,3,IV,de,7,40,5,6,1,1.2")
    stats = run_sweep(specs, tmp_path)
    assert (stats.skipped, stats.done) == (3, len(specs) - 3)
    rows = read_results(tmp_path / "results.csv")
    assert len(rows) == len(specs) and rows[:3] == first
    assert len({row_key(r) for r in rows}) == len(specs)
    assert run_sweep(specs, tmp_path).done == 0
    # The resumed sweep's numbers are those of one uninterrupted sweep.
    fresh = tmp_path / "fresh"
    run_sweep(specs, fresh)
    ref = {row_key(r): r for r in read_results(fresh / "results.csv")}
    assert sum(r["evaluations"] for r in rows) == sum(r["evaluations"] for r in ref.values())
    for r in rows:
        assert {k: r[k] for k in ("F", "feasible", "gc", "evaluations")} == {
            k: ref[row_key(r)][k] for k in ("F", "feasible", "gc", "evaluations")}


def _same_results(a: list[dict], b: list[dict]) -> None:
    ra, rb = ({row_key(r): r for r in rows} for rows in (a, b))
    assert set(ra) == set(rb)
    for k in ra:
        for col in COLUMNS:
            if col not in KEY_COLUMNS and col != "runtime_s":
                assert ra[k][col] == rb[k][col], (k, col)


def test_process_pool_matches_in_process(tmp_path):
    _needs_dems()
    specs = [s for s in suite_runs("quick", 2, max_iterations=5) if s.config.table == "3"][:4]
    run_sweep(specs, tmp_path / "one", jobs=1)
    stats = run_sweep(specs, tmp_path / "two", jobs=2)
    assert stats.done == 4
    _same_results(read_results(tmp_path / "one" / "results.csv"), read_results(tmp_path / "two" / "results.csv"))


def test_dask_executor_matches_local(tmp_path):
    _needs_dems()
    distributed = pytest.importorskip("distributed")
    specs = suite_runs("quick", 2, max_iterations=5)
    run_sweep(specs, tmp_path / "local", jobs=1)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        stats = run_sweep(specs, tmp_path / "dask", executor="dask", scheduler=cluster.scheduler_address)
    assert (stats.done, stats.executor) == (len(specs), "dask")
    _same_results(read_results(tmp_path / "local" / "results.csv"), read_results(tmp_path / "dask" / "results.csv"))


def test_cli_user_errors(tmp_path):
    runner = CliRunner()
    res = runner.invoke(main, ["bench", "--suite", "quick", "--executor", "dask", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "error: --executor dask needs --scheduler" in res.output
    res = runner.invoke(main, ["bench", "--suite", "quick", "--scheduler", "tcp://127.0.0.1:1", "--out",
                               str(tmp_path)])
    assert res.exit_code == 2 and "error: --scheduler is only used with --executor dask" in res.output
    res = runner.invoke(main, ["bench", "--suite", "quick", "--runs", "0", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "error: Invalid value for '--runs': 0 is not in the range 1<=x<=10000" in res.output
    (tmp_path / "results.csv").write_text("not,a,results,file\n")
    res = runner.invoke(main, ["bench", "--suite", "quick", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "not a results file" in res.output
