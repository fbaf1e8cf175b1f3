"""The progress lines on stderr: an optimisation's, one per generation; a sensitivity analysis' or a DOE's."""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Callable, TextIO

from cosim_opt.execution.protocol import Runner
from cosim_opt.fmi.loop_info import loop_info_line
from cosim_opt.optimisers.settings import Settings
from cosim_opt.problem.records import Generation
from cosim_opt.problem.study import Study


class Progress:
    """One line per generation: evaluations, speed, front size, best objectives, time left,
    the runner and its live workers."""

    def __init__(self, study: Study, stream: TextIO | None = None) -> None:
        self.study = study
        self.labels = [f"{o.name} (max)" if o.sense == "max" else o.name for o in study.objectives]
        self.runner: Runner | None = None
        self.stream = stream

    def attach(self, run_dir: Path, runner: Runner) -> None:
        """Called once the study is checked and the runner is up."""
        self.runner = runner
        feeds = {inp.input: inp.fed()[1:] for case in self.study.cases() for inp in case.signals()}
        loop = f"; {loop_info_line(runner.loop_info, feeds)}" if runner.loop_info else ""
        print(f"study '{self.study.name}': {len(self.study.design_variables)} design variables, "
              f"{len(self.study.objectives)} objectives; writing {run_dir}/; runner: {runner.name}, "
              f"{runner.live_workers} live workers{loop}", file=self.stream or sys.stderr, flush=True)

    def __call__(self, g: Generation, settings: Settings) -> None:
        total = settings.generations or settings.max_generations
        left = g.seconds / g.number * (total - g.number)
        if settings.max_evaluations:  # the budget may end the run first
            left = min(left, g.seconds / g.evaluations * (settings.max_evaluations - g.evaluations))
        bound = "" if settings.generations and not settings.max_evaluations else "<= "
        best = " ".join(f"{n} {v:.4g}" for n, v in zip(self.labels, g.best))  # own values (a maximised one's max)
        failed = f"  failed {g.failed}" if g.failed else ""
        model = f"  model error {100 * g.model_error:.2g} %" if g.model_error is not None else ""
        runner = f"  [{self.runner.name}, {self.runner.live_workers} live]" if self.runner is not None else ""
        evals = f"{g.evaluations:>6}" + (f"/{settings.max_evaluations}" if settings.max_evaluations else "")
        label = "round" if settings.algorithm == "surrogate" else "gen"
        print(f"{label} {g.number:>4}/{total}  evals {evals}  {g.evaluations / g.seconds:6.1f} ev/s  "
              f"front {g.n_front:>4}  best {best}  HV {g.hypervolume:.5g}{model}{failed}{runner}  "
              f"left {bound}{duration(left)}", file=self.stream or sys.stderr, flush=True)


def duration(seconds: float) -> str:
    m, s = divmod(int(round(seconds)), 60)
    return f"{m}m{s:02d}s" if m else f"{s}s"


def analysis_progress(label: str) -> Callable[[int, int, int, float, int, Runner], None]:
    """The progress line of a sensitivity analysis or a DOE."""
    def show(done: int, total: int, simulated: int, seconds: float, failed: int, runner: Runner) -> None:
        rate = simulated / seconds if seconds > 0 else 0.0
        left = (total - done) / rate if rate > 0 else 0.0
        print(f"{label}: {done:>6}/{total} samples  {rate:6.1f} ev/s  failed {failed}  "
              f"[{runner.name}, {runner.live_workers} live]  left {duration(left)}", file=sys.stderr, flush=True)
    return show
