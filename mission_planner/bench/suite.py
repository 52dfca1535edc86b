"""Benchmark suites (SPEC.md §7) and the sweep runner: independent runs, streamed to `results.csv`.

A run is one (suite, table, case, algorithm, Nw, m, iterations, Nd, seed); run k of a configuration uses
seed k. Runs go to local processes (`concurrent.futures.ProcessPoolExecutor`) or to an existing Dask
cluster; each finished run is appended to `results.csv` (one flushed row) and to `runs.jsonl` (its
gbest history and best route as lat, lon, alt AMSL, for the report's figures). A sweep that is stopped
resumes where it stopped: finished keys found in `results.csv` are skipped, and a truncated last line
(the process killed mid-write) is dropped and its run redone.
"""

from __future__ import annotations

import csv
import io
import json
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from mission_planner.bench.cases import TABLE1_NW, case_path
from mission_planner.errors import MissionPlannerError

EXAMPLES_DIR = Path(__file__).resolve().parents[2] / "examples"
TERMS = ("length", "altitude", "threat", "collision", "turn", "slope")
KEY_COLUMNS = ("suite", "table", "case", "algorithm", "Nw", "particles", "iterations", "divisions", "seed")
COLUMNS = KEY_COLUMNS + ("F",) + TERMS + ("feasible", "gc", "evaluations", "runtime_s")
RESULTS_CSV = "results.csv"
RUNS_JSONL = "runs.jsonl"
SWEEP_JSON = "sweep.json"
SUITES = ("paper", "quick")
PROBLEM_STATEMENT = ("Problem solved: the paper's (SPEC.md §2–4), built by `planning.build_problem(paper_collision="
                     "True)`: the collision term tests Nd dividing points per segment against the ground itself. "
                     "`plan` solves the mission's problem instead (the ground plus min_clearance_m and a derived "
                     "margin at DEM resolution) and proves the route as flown; these tables compare optimisers, "
                     "not missions.")
# Table 3 and Table 5 algorithms in the paper's row order (SPEC.md §7).
TABLE3_ALGORITHMS = ("de", "dcastar-pso", "pso", "qpso", "aiwpso", "psopc")
# Table 5 names Nd = 5 for DCA*PSO; every algorithm gets the same problem (Nd = 5) so that F compares.
TABLE5 = (("cso", 200, 5), ("ccpso2", 200, 5), ("dmspso", 60, 5), ("slpso", 100, 5), ("dcastar-pso", 200, 5))
DCASTAR = "dcastar-pso"
# DCA*PSO's paper parameters (Table 1 and 4); the baselines' registry defaults are the paper's (Table 2, 4).
DCASTAR_PARAMS = {"w": 0.73, "c1": 1.5, "c2": 1.5}

Key = tuple[str, str, str, str, int, int, int, int, int]


@dataclass(frozen=True)
class Config:
    """One row of a paper table: an algorithm on a case with its swarm size, iterations and Nd."""

    suite: str
    table: str  # "1", "3", "5"
    case: str  # "I".."V"
    algorithm: str
    nw: int
    particles: int
    iterations: int
    divisions: int
    params: dict[str, Any] = field(default_factory=dict, hash=False, compare=False)

    def runs(self, n: int) -> list[RunSpec]:
        """The first `n` runs of this configuration (run k uses seed k)."""
        return [RunSpec(self, k) for k in range(n)]


@dataclass(frozen=True)
class RunSpec:
    """One independent run: a configuration and a seed."""

    config: Config
    seed: int

    @property
    def key(self) -> Key:
        c = self.config
        return (c.suite, c.table, c.case, c.algorithm, c.nw, c.particles, c.iterations, c.divisions, self.seed)

    @property
    def work(self) -> float:
        """A rough cost estimate, to start the longest runs first (CCPSO2 evaluates far more routes)."""
        c = self.config
        scale = 30.0 if c.algorithm == "ccpso2" else 1.0
        return scale * c.particles * c.iterations * (c.nw + 1) * c.divisions


def _params(algorithm: str) -> dict[str, Any]:
    return dict(DCASTAR_PARAMS) if algorithm == DCASTAR else {}


def suite_configs(name: str, algorithms: Iterable[str] | None = None,
                  max_iterations: int | None = None) -> list[Config]:
    """The configurations of suite `name` ("paper" or "quick").

    `algorithms` (default: every algorithm in REGISTRY) drops configurations whose algorithm is not
    available; `max_iterations` caps t_max (a quick check of the machinery, not a paper result).
    """
    if algorithms is None:
        from mission_planner.optimizers import REGISTRY

        algorithms = REGISTRY
    have = set(algorithms)
    out: list[Config] = []
    if name == "paper":
        # Table 1: DCA*PSO alone, m = 100, t_max = 100, c1 = c2 = 1.5, Nd = 6.
        for case, nws in TABLE1_NW.items():
            out += [Config(name, "1", case, DCASTAR, nw, 100, 100, 6, _params(DCASTAR)) for nw in nws]
        # Table 3: m = 100, 200 iterations; case IV Nw = 7, case V Nw = 10.
        for case, nw in (("IV", 7), ("V", 10)):
            out += [Config(name, "3", case, alg, nw, 100, 200, 6, _params(alg)) for alg in TABLE3_ALGORITHMS]
        # Table 5: case III, Nw = 100; iterations as Table 1 for case III (Fig. 11 runs to 100).
        out += [Config(name, "5", "III", alg, 100, m, 100, nd, _params(alg)) for alg, m, nd in TABLE5]
    elif name == "quick":
        out.append(Config(name, "1", "I", DCASTAR, 5, 40, 40, 6, _params(DCASTAR)))
        out += [Config(name, "3", "IV", alg, 7, 40, 60, 6, _params(alg)) for alg in ("de", DCASTAR, "pso")]
        out += [Config(name, "5", "III", alg, 100, 30, 15, nd, _params(alg)) for alg, nd in (("cso", 6), (DCASTAR, 5))]
    else:
        raise MissionPlannerError(f"unknown suite {name!r}: choose one of {', '.join(SUITES)}")
    out = [c for c in out if c.algorithm in have]
    if max_iterations is not None:
        out = [replace(c, iterations=min(c.iterations, int(max_iterations))) for c in out]
    return out


def suite_runs(name: str, runs: int, algorithms: Iterable[str] | None = None,
               max_iterations: int | None = None) -> list[RunSpec]:
    """Every run of suite `name`: each configuration × seeds 0..runs-1."""
    if runs < 1:
        raise MissionPlannerError(f"--runs must be at least 1 (got {runs})")
    return [r for c in suite_configs(name, algorithms, max_iterations) for r in c.runs(runs)]


# --------------------------------------------------------------------------------------------------
# One run (in a worker process or a Dask worker): Scenario and Problem cached per worker.

_SCENARIOS: dict[tuple[str, str], Any] = {}
_PROBLEMS: dict[tuple[str, str, int, int], Any] = {}


def _scenario(examples_dir: str, case: str):
    key = (examples_dir, case)
    if key not in _SCENARIOS:
        from mission_planner.scenario import load_scenario

        _SCENARIOS[key] = load_scenario(case_path(Path(examples_dir), case))
    return _SCENARIOS[key]


def _problem(examples_dir: str, case: str, nw: int, nd: int):
    key = (examples_dir, case, nw, nd)
    if key not in _PROBLEMS:
        from mission_planner.planning import build_problem

        if len(_PROBLEMS) > 32:
            _PROBLEMS.clear()
        # The paper's problem (PROBLEM_STATEMENT), from the pipeline `plan` uses: the collision surface
        # is the ground itself, Nd dividing points per segment.
        _PROBLEMS[key] = build_problem(_scenario(examples_dir, case), paper_collision=True, n_waypoints=nw,
                                       divisions=nd)
    return _PROBLEMS[key]


def run_one(spec: RunSpec, examples_dir: str | os.PathLike[str] = EXAMPLES_DIR) -> dict[str, Any]:
    """Run one benchmark run; returns {"row": CSV row dict, "history": [...], "route_lla": [[lat, lon, alt]]}."""
    from mission_planner.optimizers import run_optimizer

    c = spec.config
    problem = _problem(str(examples_dir), c.case, c.nw, c.divisions)
    res = run_optimizer(c.algorithm, problem, spec.seed, c.iterations, c.particles, **c.params)
    full = np.vstack([problem.start, res.route, problem.goal])
    lla = problem.scenario.to_geodetic(full)
    row: dict[str, Any] = dict(zip(KEY_COLUMNS, spec.key, strict=True))
    row["F"] = float(res.cost)
    row.update({t: float(res.terms[t]) for t in TERMS})
    row.update(feasible=bool(res.feasible), gc=res.gc, evaluations=int(res.evaluations),
               runtime_s=float(res.runtime_s))
    return {"row": row, "history": [float(h) for h in res.history], "route_lla": np.round(lla, 7).tolist()}


# --------------------------------------------------------------------------------------------------
# results.csv: reading (tolerating a truncated last line), keys, appending.

def _parse_row(raw: dict[str, str]) -> dict[str, Any]:
    row: dict[str, Any] = {k: raw[k] for k in ("suite", "table", "case", "algorithm")}
    for k in ("Nw", "particles", "iterations", "divisions", "seed", "evaluations"):
        row[k] = int(raw[k])
    for k in ("F",) + TERMS + ("runtime_s",):
        row[k] = float(raw[k])
    if raw["feasible"] not in ("True", "False"):
        raise ValueError(f"feasible={raw['feasible']!r}")
    row["feasible"] = raw["feasible"] == "True"
    row["gc"] = int(raw["gc"]) if raw["gc"] != "" else None
    return row


def row_key(row: dict[str, Any]) -> Key:
    """The run key of a results row."""
    return tuple(row[k] for k in KEY_COLUMNS)  # type: ignore[return-value]


def read_results(path: str | os.PathLike[str], repair: bool = False) -> list[dict[str, Any]]:
    """Typed rows of a results.csv. A truncated or unreadable last line is skipped (and cut off the file
    when `repair`); any other bad line is a MissionPlannerError naming it."""
    path = Path(path)
    if not path.exists():
        return []
    data = path.read_bytes()
    text = data.decode("utf-8", errors="replace")
    lines = text.splitlines(keepends=True)
    if not lines:
        return []
    header = next(csv.reader([lines[0]]))
    if tuple(header) != COLUMNS:
        raise MissionPlannerError(f"{path}: not a results file of this version (columns {header}); "
                                  "use another --out directory")
    rows: list[dict[str, Any]] = []
    good_bytes = len(lines[0].encode("utf-8"))
    for i, line in enumerate(lines[1:], start=2):
        last = i == len(lines)
        try:
            if not line.endswith("\n"):
                raise ValueError("no line end")
            fields = next(csv.reader([line]))
            if len(fields) != len(COLUMNS):
                raise ValueError(f"{len(fields)} fields")
            rows.append(_parse_row(dict(zip(COLUMNS, fields, strict=True))))
        except (ValueError, KeyError, StopIteration) as exc:
            if last:
                break
            raise MissionPlannerError(f"{path}:{i}: unreadable results row ({exc})") from None
        good_bytes += len(line.encode("utf-8"))
    if repair and good_bytes < len(data):
        with open(path, "r+b") as fh:
            fh.truncate(good_bytes)
    return rows


def read_runs(path: str | os.PathLike[str]) -> dict[Key, dict[str, Any]]:
    """The stored history and route of each run in runs.jsonl (the last line of a key wins; a truncated
    last line is skipped)."""
    path = Path(path)
    out: dict[Key, dict[str, Any]] = {}
    if not path.exists():
        return out
    for line in path.read_text(errors="replace").splitlines():
        try:
            rec = json.loads(line)
            out[tuple(rec["key"])] = rec  # type: ignore[index]
        except (ValueError, KeyError, TypeError):
            continue
    return out


def _repair_jsonl(path: Path) -> None:
    if path.exists():
        data = path.read_bytes()
        if data and not data.endswith(b"\n"):
            with open(path, "r+b") as fh:
                fh.truncate(data.rfind(b"\n") + 1)


def _csv_line(row: dict[str, Any]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(
        ["" if row[k] is None else (repr(row[k]) if isinstance(row[k], float) else row[k]) for k in COLUMNS])
    return buf.getvalue()


class ResultWriter:
    """Appends finished runs to results.csv and runs.jsonl, one flushed line each."""

    def __init__(self, out_dir: str | os.PathLike[str]):
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.csv_path = self.out_dir / RESULTS_CSV
        self.jsonl_path = self.out_dir / RUNS_JSONL
        self.rows = read_results(self.csv_path, repair=True)
        _repair_jsonl(self.jsonl_path)
        self.done: set[Key] = {row_key(r) for r in self.rows}
        new = not self.csv_path.exists() or self.csv_path.stat().st_size == 0
        self._csv = open(self.csv_path, "a", newline="", encoding="utf-8")
        self._jsonl = open(self.jsonl_path, "a", encoding="utf-8")
        if new:
            self._csv.write(",".join(COLUMNS) + "\n")
            self._csv.flush()

    def add(self, outcome: dict[str, Any]) -> None:
        """Store one finished run (history first, so a row in results.csv always has its history)."""
        row = outcome["row"]
        key = row_key(row)
        self._jsonl.write(json.dumps({"key": list(key), "history": outcome["history"],
                                      "route_lla": outcome["route_lla"]}) + "\n")
        self._jsonl.flush()
        self._csv.write(_csv_line(row))
        self._csv.flush()
        self.rows.append(row)
        self.done.add(key)

    def close(self) -> None:
        self._csv.close()
        self._jsonl.close()

    def __enter__(self) -> ResultWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------------------------------
# The sweep.

@dataclass
class SweepStats:
    """What one call of `run_sweep` did."""

    total: int  # runs in the suite
    skipped: int  # already in results.csv
    done: int  # finished by this call
    wall_s: float
    executor: str
    workers: int


ProgressFn = Callable[[int, int, dict[str, Any]], None]


def _dask_client(scheduler: str | None):
    if not scheduler:
        raise MissionPlannerError("--executor dask needs --scheduler ADDRESS (e.g. tcp://10.0.0.5:8786)")
    try:
        from distributed import Client
    except ImportError:
        raise MissionPlannerError("--executor dask needs dask.distributed: pip install 'dask[distributed]'") from None
    try:
        return Client(scheduler, timeout=20, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise MissionPlannerError(f"--scheduler {scheduler}: cannot connect to the Dask scheduler ({exc})") from None


def check_cases(specs: Sequence[RunSpec], examples_dir: str | os.PathLike[str]) -> None:
    """Load each case's scenario once here, so a missing DEM or bad file is a user error before any run."""
    for case in sorted({s.config.case for s in specs}):
        _scenario(str(examples_dir), case)


def run_sweep(specs: Sequence[RunSpec], out_dir: str | os.PathLike[str], jobs: int = 1, executor: str = "local",
              scheduler: str | None = None, examples_dir: str | os.PathLike[str] = EXAMPLES_DIR,
              progress: ProgressFn | None = None) -> SweepStats:
    """Run every spec whose key is not yet in `out_dir/results.csv`, appending each as it finishes.

    `executor="local"`: `jobs` processes (in this process when `jobs == 1`); `"dask"`: the cluster at
    `scheduler`. `progress(done, total_to_do, row)` is called after each finished run.
    """
    if executor not in ("local", "dask"):
        raise MissionPlannerError(f"--executor {executor!r}: choose local or dask")
    if jobs < 1:
        raise MissionPlannerError(f"--jobs must be at least 1 (got {jobs})")
    if executor == "dask" and not scheduler:
        raise MissionPlannerError("--executor dask needs --scheduler ADDRESS (e.g. tcp://10.0.0.5:8786)")
    keys = [s.key for s in specs]
    if len(set(keys)) != len(keys):
        raise MissionPlannerError("duplicate runs in the suite")
    examples = str(Path(examples_dir).resolve())
    t0 = time.perf_counter()
    with ResultWriter(out_dir) as writer:
        todo = sorted((s for s in specs if s.key not in writer.done), key=lambda s: -s.work)
        skipped = len(specs) - len(todo)
        n = 0

        def finish(outcome: dict[str, Any]) -> None:
            nonlocal n
            writer.add(outcome)
            n += 1
            if progress is not None:
                progress(n, len(todo), outcome["row"])

        workers = jobs
        if todo:
            check_cases(todo, examples)
        if todo and executor == "dask":
            client = _dask_client(scheduler)
            try:
                from distributed import as_completed

                workers = max(1, sum(client.nthreads().values()))
                futures = [client.submit(run_one, s, examples, pure=False)
                           for s in todo]
                try:
                    for fut in as_completed(futures, loop=client.loop):
                        finish(fut.result())
                finally:
                    client.cancel([f for f in futures if not f.done()])
            finally:
                client.close()
        elif todo and jobs == 1:
            for s in todo:
                finish(run_one(s, examples))
        elif todo:
            import multiprocessing
            from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

            # spawn: the parent may hold threads (numba, a Dask client); forking those is unsafe.
            with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
                pending = {pool.submit(run_one, s, examples) for s in todo}
                try:
                    while pending:
                        ready, pending = wait(pending, return_when=FIRST_COMPLETED)
                        for fut in ready:
                            finish(fut.result())
                finally:
                    for fut in pending:
                        fut.cancel()
    return SweepStats(total=len(specs), skipped=skipped, done=n, wall_s=time.perf_counter() - t0,
                      executor=executor, workers=workers)


def record_sweep(out_dir: str | os.PathLike[str], stats: SweepStats, suite: str, runs: int,
                 code: dict[str, Any] | None = None) -> dict[str, Any]:
    """Add this call's wall time and code state (`code_state()` taken when it started) to out_dir/sweep.json
    (a resumed sweep adds up its sessions)."""
    import platform

    path = Path(out_dir) / SWEEP_JSON
    info: dict[str, Any] = {}
    if path.exists():
        try:
            info = json.loads(path.read_text())
        except ValueError:
            info = {}
    from mission_planner.optimizers import REGISTRY

    code = code if code is not None else code_state()
    session = {**asdict(stats), "suite": suite, "runs": runs, "finished_at": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
               "commit": code["commit"], "uncommitted": code["uncommitted"]}
    info.setdefault("sessions", []).append(session)
    info.update(suite=suite, machine=f"{platform.machine()} {platform.processor() or ''}".strip(),
                cpus=os.cpu_count(), python=platform.python_version(), algorithms=list(REGISTRY),
                wall_s=sum(s["wall_s"] for s in info["sessions"] if s["done"]))
    from mission_planner.export.atomic import atomic_write_text

    atomic_write_text(path, json.dumps(info, indent=2) + "\n")
    return info


def code_state() -> dict[str, Any]:
    """The checkout's HEAD commit and the package files with uncommitted changes (the code a sweep ran)."""
    import subprocess

    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                              timeout=10).stdout.strip()
        status = subprocess.run(["git", "status", "--porcelain", "--", "mission_planner"], cwd=root,
                                capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return {"commit": "", "uncommitted": []}
    changed = sorted(line[3:] for line in status.splitlines() if line[:2].strip() and not line.endswith("/"))
    return {"commit": head, "uncommitted": changed}
