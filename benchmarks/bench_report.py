"""Reporting, before and after the time responses were stored: the paper's default run and a
second `cosim-opt report` of it, on the code of a git revision before (default fe73feb, the last
that re-simulated the front in the main process at every report) and on this tree's.

    python benchmarks/bench_report.py [--generations 30] [--workers 2] [--before fe73feb]

Both versions run the same command in turn, on the same FMU build, each as its own process;
the reporting times are provenance.json's "seconds_reporting". Also prints what the stored
responses cost the store: a finished paper run (200 generations of 120) must stay under 1 KB
per evaluation. Goal: the paper's default run reports in <= 3 s on a quiet machine.

Measured (30 generations, 2 workers, a 2-core machine shared with other jobs): the response
step 1.77 s serially in the main process, 1.57 s on the 2 workers (at the end of a run, once),
0.02 s from the store (every report after); reporting at the end of the run 13.0 -> 9.0 s; a
second report 7.9 -> 7.7 s, the rest being the figures (matplotlib) and the front's selection.
Stored responses: 12.4 KB per design, 1.5 MB for the front; 0.88 KB per evaluation projected
for a finished paper run.
"""
from __future__ import annotations

import argparse
import io
import json
import os
import resource
import sqlite3
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np
from common import ROOT, build_fmu, interleaved_times, spread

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
    from cosim_opt.problem.study import study_from_dict

    stored, empty = RunStore(run_dir), run_dir.parent / "without-responses"
    empty.mkdir()
    with sqlite3.connect(empty / "run.sqlite") as db:
        stored.db.backup(db)
        db.execute("DELETE FROM responses")
    bare = RunStore(empty)  # opened to read: it simulates what it lacks and stores nothing
    recorded = stored.meta().study
    assert recorded is not None
    with Evaluator(study_from_dict(recorded), fmu) as evaluator:
        X = np.array([e.x for e in result_set(stored, 120)] + [evaluator.reference_design])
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
    parser.add_argument("--before", default="fe73feb", help="git revision of the code to compare with")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        tmp = Path(folder)
        fmu = build_fmu.build(tmp / "halfcar.fmu")
        sources = {"before": export_source(args.before, tmp / "before"), "after": ROOT / "src"}
        runs = {label: tmp / label / "run" for label in sources}
        measured: dict[str, dict[str, tuple[float, float, float]]] = {label: {} for label in sources}
        for step in ("run", "report"):
            for label, src in sources.items():
                command = ["run", "--fmu", str(fmu), "--out", str(runs[label]), "--generations",
                           str(args.generations), "--workers", str(args.workers)] if step == "run" \
                    else ["report", str(runs[label])]
                wall, cpu = cosim_opt(src, *command)
                measured[label][step] = (seconds_reporting(runs[label]), wall, cpu)
        same_front = (runs["before"] / "pareto.csv").read_bytes() == (runs["after"] / "pareto.csv").read_bytes()
        size, evaluations, responses, blob = store_sizes(runs["after"])
        alone = responses_step(runs["after"], fmu, args.workers, args.repeats)

    print(f"\nthe paper's study, {args.generations} generations of 120, {args.workers} workers "
          f"(before: {args.before}, after: this tree); the same front: {'yes' if same_front else 'NO'}")
    print(f"{'':36}{'before':>9}{'after':>9}{'before/after':>14}")
    for step, what in (("run", "reporting at the end of the run"), ("report", "a second cosim-opt report")):
        (b, b_wall, b_cpu), (a, a_wall, a_cpu) = measured["before"][step], measured["after"][step]
        print(f"  {what:34}{b:8.2f}s{a:8.2f}s{b / a:13.1f}x   (seconds_reporting)")
        print(f"  {'  the whole ' + step + ', wall':34}{b_wall:8.1f}s{a_wall:8.1f}s{b_wall / a_wall:13.1f}x")
        print(f"  {'  the whole ' + step + ', CPU':34}{b_cpu:8.1f}s{a_cpu:8.1f}s{b_cpu / a_cpu:13.1f}x   "
              "(every process)")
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


if __name__ == "__main__":
    main()
