"""The one co-simulation stack against the two it replaced (issue 30): benchmarks/bench_native.py
(a single native FMU) and benchmarks/bench_system.py (the split half car) run by the code before
(a git worktree of it, through PYTHONPATH) and by this code, alternately in subprocesses (before,
after, before, after, ...) so that the machine's load hits both alike; each figure per design
reported as the median (min-max) over the runs of each benchmark's own median, and the change
as the ratio of the medians and as the median (min to max) of each run's own after/before
(the two sides of a run ran next to each other, under the same load).

    git worktree add --detach /tmp/stack-before <commit before>
    python benchmarks/bench_stack.py [--before /tmp/stack-before] [--runs 5] [--rounds 5] [--designs 10]
"""
from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
from pathlib import Path

AFTER = Path(__file__).resolve().parents[1]
FIGURES = {  # benchmark -> the labels of its per-design lines
    "bench_native.py": ("(b) evaluator, Python loop", "(c) evaluator, compiled loop"),
    "bench_system.py": ("(a) components alone, summed", "(b) system, compiled master",
                        "(c) system, Python reference loop", "(d) evaluator over the system"),
}


def run(root: Path, bench: str, rounds: int, designs: int) -> dict[str, float]:
    """One run of a benchmark by the code under root: its figures' medians, ms per design."""
    env = {**os.environ, "PYTHONPATH": str(root / "src")}
    done = subprocess.run([sys.executable, str(root / "benchmarks" / bench), "--rounds", str(rounds),
                           "--designs", str(designs)], capture_output=True, text=True, env=env, cwd=root / "benchmarks")
    if done.returncode != 0:
        raise SystemExit(f"{bench} under {root} failed:\n{done.stderr[-2000:]}")
    figures = {}
    for label in FIGURES[bench]:
        found = re.search(re.escape(label) + r"\s+([0-9.]+) ms", done.stdout)
        if found is None:
            raise SystemExit(f"{bench} under {root}: no line {label!r} in\n{done.stdout}")
        figures[label] = float(found.group(1))
    return figures


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--before", type=Path, default=Path("/tmp/stack-before"))
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--designs", type=int, default=10)
    args = parser.parse_args()
    results: dict[str, dict[str, dict[str, list[float]]]] = {
        bench: {side: {label: [] for label in labels} for side in ("before", "after")}
        for bench, labels in FIGURES.items()}
    for i in range(args.runs):
        for bench in FIGURES:
            for side, root in (("before", args.before), ("after", AFTER)) if i % 2 == 0 else \
                    (("after", AFTER), ("before", args.before)):
                for label, value in run(root, bench, args.rounds, args.designs).items():
                    results[bench][side][label].append(value)
        print(f"run {i + 1} of {args.runs} done", file=sys.stderr, flush=True)
    print(f"ms per design, median (min-max) of {args.runs} alternating runs "
          f"({args.rounds} rounds of {args.designs} designs each):")
    for bench, sides in results.items():
        print(bench)
        for label in FIGURES[bench]:
            before, after = sides["before"][label], sides["after"][label]
            change = statistics.median(after) / statistics.median(before) - 1
            paired = [a / b - 1 for a, b in zip(after, before)]  # each run's two sides, next to each other in time
            print(f"  {label:<36} before {statistics.median(before):7.3f} ({min(before):.3f}-{max(before):.3f})"
                  f"  after {statistics.median(after):7.3f} ({min(after):.3f}-{max(after):.3f})  {change:+.1%}"
                  f"  paired {statistics.median(paired):+.1%} ({min(paired):+.1%} to {max(paired):+.1%})")


if __name__ == "__main__":
    main()
