"""Reporting the paper's default run, on the code of a git revision before (default 8ee9941, the
last that drew every figure at every report, serially in the main process) and on this tree's.

    python benchmarks/bench_report.py [--generations 30] [--workers 2] [--reports 3] [--before 8ee9941]

Both versions run the same commands in turn, on the same FMU build, each as its own process:
the run (its report at the end), then `--reports` rounds of `cosim-opt report` twice: once
with the figures to draw (this tree's key file .figures.json removed first: what the end of a
run costs) and once as it comes (this tree's figures are then current). The reporting times are
provenance.json's "seconds_reporting", medians (min-max). Then a cProfile of this tree's
`report` with the figures to draw (the main process: the drawing processes are not in it), the
time-response step alone, and what the stored responses cost the store: a finished paper run
(200 generations of 120) must stay under 1 KB per evaluation. Goal: the paper's default run
reports in <= 3 s on a quiet machine.

Measured on 2026-12-16 (30 generations, 2 workers, the 2-core machine shared with three other
engineers' jobs): see docs/speed.md, under bench_report.py.
"""
from __future__ import annotations

import argparse
import io
import cProfile
import json
import os
import pstats
import resource
import sqlite3
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np
from common import ROOT, build_fmu, interleaved_times, ratio_spread, spread

CLI = "from cosim_opt.cli import main; raise SystemExit(main())"
PAPER_EVALUATIONS = 200 * 120


def cosim_opt(src: Path, *args: str) -> tuple[float, float]:
    """Run the CLI of the code under `src` in its own process: its wall time and the CPU time
    of it and its workers (what a busy machine changes least)."""
    cpu0, t0 = _children_cpu(), time.perf_counter()
    subprocess.run([sys.executable, "-c", CLI, *args], check=True, stdout=subprocess.DEVNULL,
                   env={**os.environ, "PYTHONPATH": str(src)})
    return time.perf_counter() - t0, _children_cpu() - cpu0


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def responses_step(run_dir: Path, fmu: Path, workers: int, repeats: int) -> dict[str, list[float]]:
    """The report's time-response step alone, in this process, side by side: the front and the
    reference simulated serially here (what every report did before), on `workers` worker
    processes (the end of a run, once), and read from the store (every report after)."""
    from cosim_opt.campaigns.optimisation import front_responses
    from cosim_opt.campaigns.store import RunStore
    from cosim_opt.execution.local import ProcessRunner, SerialRunner
    from cosim_opt.optimisers.loop import result_set
    from cosim_opt.problem.evaluator import Evaluator
    from cosim_opt.problem.study_file import study_from_dict

    stored, empty = RunStore(run_dir), run_dir.parent / "without-responses"
    empty.mkdir()
    with sqlite3.connect(empty / "run.sqlite") as db:
        stored.db.backup(db)
        db.execute("DELETE FROM responses")
    bare = RunStore(empty)  # opened to read: it simulates what it lacks and stores nothing
    recorded = stored.meta().study
    assert recorded is not None
    with Evaluator.open(study_from_dict(recorded), fmu) as evaluator:
        X = np.array([e.x for e in result_set(evaluator.study, stored, 120)] + [evaluator.reference_design])
        serial = SerialRunner(evaluator.study, fmu, evaluator)
        processes = ProcessRunner(evaluator.study, fmu, workers)
        try:
            processes.responses(X[:2], lambda i, r: None)  # the workers are up, as at the end of a run
            return interleaved_times({
                "serial here": lambda: front_responses(bare, serial, evaluator, X),
                f"{workers} workers": lambda: front_responses(bare, processes, evaluator, X),
                "stored": lambda: front_responses(stored, serial, evaluator, X)}, repeats)
        finally:
            processes.close()
            stored.close()
            bare.close()


def profile_report(src: Path, run_dir: Path, top: int) -> str:
    """The costliest calls of one `report` with the figures to draw, in the main process."""
    (run_dir / ".figures.json").unlink(missing_ok=True)
    out = run_dir.parent / "report.prof"
    subprocess.run([sys.executable, "-m", "cProfile", "-o", str(out), "-m", "cosim_opt.cli", "report", str(run_dir)], check=True,
                   stdout=subprocess.DEVNULL, env={**os.environ, "PYTHONPATH": str(src)})
    text = io.StringIO()
    pstats.Stats(str(out), stream=text).sort_stats("cumulative").print_stats(r"cosim_opt/(?!cli)", top)
    return "\n".join(line.replace(str(src) + "/", "") for line in text.getvalue().splitlines()
                     if "(" in line and "cosim_opt/" in line and "List reduced" not in line)


def seconds_reporting(run_dir: Path) -> float:
    return float(json.loads((run_dir / "provenance.json").read_text())["seconds_reporting"])


def export_source(revision: str, dest: Path) -> Path:
    """The package source of a git revision, unpacked into dest."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", revision, "src"], check=True,
                             capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(dest, filter="data")
    return dest / "src"


def store_sizes(run_dir: Path) -> tuple[int, int, int, int]:
    """(store bytes, evaluations, stored responses, their bytes)."""
    path = run_dir / "run.sqlite"
    with sqlite3.connect(f"{path.as_uri()}?mode=ro", uri=True) as db:
        evaluations = db.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0]
        responses, blob = db.execute("SELECT COUNT(*), COALESCE(SUM(LENGTH(samples)), 0) FROM responses").fetchone()
    return path.stat().st_size, evaluations, responses, blob


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--generations", type=int, default=30)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3, help="of the response step alone")
    parser.add_argument("--reports", type=int, default=3, help="rounds of cosim-opt report, each version in turn")
    parser.add_argument("--top", type=int, default=14, help="lines of the profile")
    parser.add_argument("--before", default="8ee9941", help="git revision of the code to compare with")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        tmp = Path(folder)
        fmu = build_fmu.build(tmp / "halfcar.fmu")
        sources = {"before": export_source(args.before, tmp / "before"), "after": ROOT / "src"}
        runs = {label: tmp / label / "run" for label in sources}
        steps = ("run", "report, figures to draw", "report, figures current")
        measured: dict[str, dict[str, list[tuple[float, float, float]]]] = {
            label: {step: [] for step in steps} for label in sources}
        for label, src in sources.items():
            wall, cpu = cosim_opt(src, "run", "--fmu", str(fmu), "--out", str(runs[label]), "--generations",
                                  str(args.generations), "--workers", str(args.workers))
            measured[label]["run"].append((seconds_reporting(runs[label]), wall, cpu))
        for _ in range(args.reports):
            for step in steps[1:]:
                for label, src in sources.items():
                    if step == steps[1]:
                        (runs[label] / ".figures.json").unlink(missing_ok=True)
                    wall, cpu = cosim_opt(src, "report", str(runs[label]))
                    measured[label][step].append((seconds_reporting(runs[label]), wall, cpu))
        same_front = all((runs["before"] / name).read_bytes() == (runs["after"] / name).read_bytes()
                         for name in ("pareto.csv", "table2.csv"))
        profile = profile_report(sources["after"], runs["after"], args.top)
        print_reporting(args, same_front, measured, profile)
        size, evaluations, responses, blob = store_sizes(runs["after"])
        alone = responses_step(runs["after"], fmu, args.workers, args.repeats)

    print(f"\nthe time-response step alone ({len(alone)} ways, {args.repeats} rounds, interleaved; "
          "median (min-max)):")
    for name, times in alone.items():
        print(f"  {name:14}{spread(times, 1.0, 's')}")
    per_evaluation = (size - blob) / evaluations
    projected = per_evaluation * PAPER_EVALUATIONS + blob
    print(f"\nstored responses: {responses} (front and reference, per load case), {blob / 1e6:.2f} MB, "
          f"{blob / max(responses, 1) / 1e3:.1f} KB each")
    print(f"store: {size / 1e6:.2f} MB for {evaluations} evaluations; a finished paper run of "
          f"{PAPER_EVALUATIONS} evaluations ~ {projected / 1e6:.1f} MB, {projected / PAPER_EVALUATIONS / 1e3:.2f} KB "
          "per evaluation (goal < 1 KB)")


def print_reporting(args: argparse.Namespace, same_front: bool,
                    measured: dict[str, dict[str, list[tuple[float, float, float]]]], profile: str) -> None:
    """The reporting times side by side, then the profile."""
    print(f"\nthe paper's study, {args.generations} generations of 120, {args.workers} workers "
          f"(before: {args.before}, after: this tree); the same pareto.csv and table2.csv: "
          f"{'yes' if same_front else 'NO'}")
    print(f"seconds_reporting, median (min-max) of {args.reports} (the run: 1); before/after paired per round")
    print(f"  {'':26}{'before':>22}{'after':>22}{'before/after':>22}")
    for step in measured["after"]:
        before, after = ([m[0] for m in measured[label][step]] for label in measured)
        print(f"  {step:26}{spread(before, 1.0, 's'):>22}{spread(after, 1.0, 's'):>22}"
              f"{ratio_spread(before, after):>22}")
        walls = [[m[1] for m in measured[label][step]] for label in measured]
        print(f"  {'  the whole command, wall':26}{spread(walls[0], 1.0, 's'):>22}{spread(walls[1], 1.0, 's'):>22}")
    print(f"\nthis tree's report with the figures to draw, cProfile of the main process (cumulative):\n{profile}",
          flush=True)


if __name__ == "__main__":
    main()
