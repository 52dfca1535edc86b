"""`mission-planner bench`: the paper's experiments (SPEC.md §7) as a resumable, parallel sweep."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import click

from mission_planner.cli.options import OutputFile, OutputFolder
from mission_planner.errors import MissionPlannerError


def _progress_reporter(total: int, skipped: int, bar: bool):
    """A progress callback: a click progress bar on a terminal, else a line every ~5 % of the runs."""
    if total == 0:
        return None, None
    if bar:
        ctx = click.progressbar(length=total, label=f"runs ({skipped} already done)", file=sys.stderr,
                                show_pos=True, show_eta=True)
        pb = ctx.__enter__()

        def update(done: int, todo: int, row: dict) -> None:
            pb.update(1)

        return update, ctx
    every = max(1, total // 20)

    def line(done: int, todo: int, row: dict) -> None:
        if done % every == 0 or done == todo:
            click.echo(f"bench: {done}/{todo} runs done (last: table {row['table']} case {row['case']} "
                       f"{row['algorithm']} Nw={row['Nw']} seed {row['seed']}: F={row['F']:.4f})", err=True)

    return line, None


@click.command()
@click.option("--suite", type=click.Choice(["paper", "quick"]), default="quick", show_default=True,
              help="paper: Tables 1, 3, 5 of SPEC.md §7; quick: a small subset (under two minutes).")
@click.option("--runs", type=click.IntRange(1, 10000), default=None,
              help="Independent runs per configuration (seeds 0..runs-1; default 30 for paper, 3 for quick).")
@click.option("--jobs", type=click.IntRange(1, 1024), default=None,
              help="Local worker processes (default: the CPU count).")
@click.option("--out", "out_dir", type=OutputFolder(), default=None,
              help="Output directory (default bench-out/SUITE); an existing one is resumed.")
@click.option("--executor", type=click.Choice(["local", "dask"]), default="local", show_default=True,
              help="local: a process pool; dask: an existing Dask cluster (--scheduler) whose workers see this "
                   "checkout (examples/ and ../shared/dems) at the same path.")
@click.option("--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler address, e.g. tcp://host:8786.")
@click.option("--docs", "docs_path", type=OutputFile(make_folders=True), default=None,
              help="Also write this Markdown page (e.g. docs/benchmarks.md) with the figures beside it.")
@click.option("--report/--no-report", default=True, show_default=True, help="Write tables.md and figures at the end.")
@click.option("--progress/--no-progress", default=None, help="Progress bar (default: on a terminal only).")
@click.option("--max-iterations", type=click.IntRange(1, 1000000), default=None, hidden=True,
              help="Cap t_max (tests of the machinery; not a paper result).")
def bench(suite, runs, jobs, out_dir, executor, scheduler, docs_path, report, progress, max_iterations):
    """Run the paper's benchmark configurations and write results.csv, tables.md and figures.

    Each run (suite, table, case, algorithm, Nw, m, iterations, Nd, seed) is appended to
    DIR/results.csv as it finishes; rerunning the same command skips finished runs.
    """
    from mission_planner.bench import report as rep
    from mission_planner.bench.suite import record_sweep, run_sweep, suite_runs

    runs = runs if runs is not None else (30 if suite == "paper" else 3)
    jobs = jobs if jobs is not None else (os.cpu_count() or 1)
    if executor == "local" and scheduler:
        raise MissionPlannerError("--scheduler is only used with --executor dask")
    if executor == "dask" and not scheduler:
        raise MissionPlannerError("--executor dask needs --scheduler ADDRESS (e.g. tcp://10.0.0.5:8786)")
    out = Path(out_dir) if out_dir else Path("bench-out") / suite
    specs = suite_runs(suite, runs, max_iterations=max_iterations)
    if not specs:
        raise MissionPlannerError(f"suite {suite}: no configuration has its algorithm in the registry")
    from mission_planner.bench.suite import ResultWriter

    try:
        with ResultWriter(out) as w:  # validates (and repairs) an existing results.csv before any work
            skipped = sum(s.key in w.done for s in specs)
    except OSError as exc:  # a default bench-out/ in a folder that refuses it, or --out changed since
        raise MissionPlannerError(f"{out}: cannot write the results: {exc.strerror or exc}") from None
    todo = len(specs) - skipped
    click.echo(f"bench: suite {suite}, {len(specs)} runs ({skipped} already in {out / 'results.csv'}), "
               f"{executor} executor{'' if executor == 'dask' else f', {jobs} job(s)'}", err=True)
    from mission_planner.bench.suite import code_state

    code = code_state()  # the code the workers import now, before other edits to the checkout
    bar = sys.stderr.isatty() if progress is None else progress
    callback, ctx = _progress_reporter(todo, skipped, bar)
    try:
        stats = run_sweep(specs, out, jobs=jobs, executor=executor, scheduler=scheduler, progress=callback)
    finally:
        if ctx is not None:
            ctx.__exit__(None, None, None)
    info = record_sweep(out, stats, suite, runs, code)
    click.echo(f"bench: {stats.done} run(s) in {stats.wall_s:.1f} s (sweep total {info['wall_s']:.1f} s); "
               f"results in {out / 'results.csv'}", err=True)
    keys = [s.key for s in specs]
    if report:
        res = rep.write_report(out, keys=keys)
        click.echo(f"bench: {res['tables']} and {len(res['figures'])} figure(s) in {out / 'figures'} "
                   f"({res['report_s']:.1f} s)", err=True)
    if docs_path:
        cmd = " ".join(["mission-planner", "bench"] + sys.argv[2:]) if sys.argv[1:2] == ["bench"] else ""
        path = rep.write_docs(out, docs_path, keys=keys, command=cmd)
        click.echo(f"bench: wrote {path}", err=True)


COMMANDS = [bench]
