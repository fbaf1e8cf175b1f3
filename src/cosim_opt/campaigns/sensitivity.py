"""Which parameters matter: global sensitivity analysis (SALib) over any study, and the
lifecycle it shares with a design of experiments (campaigns.doe): started, resumed and
reported on the run directories of campaigns.rundir, like an optimisation.

`cosim-opt sensitivity` samples the study's design box with SALib (Saltelli/Sobol' or Morris
trajectories), simulates every sample (each one stored as it completes, so a killed
analysis resumes), and computes first-order and total Sobol' indices or Morris mu*, sigma
for every objective and constraint. A plan's size is checked before anything is sampled.
"""
from __future__ import annotations

import csv
import dataclasses
import html
import io
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from cosim_opt.campaigns import doe
from cosim_opt.campaigns.meta import Plan
from cosim_opt.campaigns.rundir import new_run, opened_run, timestamp, worker_count
from cosim_opt.campaigns.store import RunStore
from cosim_opt.errors import CosimOptError, StudyError
from cosim_opt.execution import make_runner
from cosim_opt.execution.robust import robust_runner
from cosim_opt.execution.protocol import Runner, evaluate_missing
from cosim_opt.execution.termination import resumable
from cosim_opt.files import write_atomic
from cosim_opt.outputs import page
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.records import Evaluation
from cosim_opt.problem.study import Study

# (samples done, samples in all, simulated this session, seconds, failed, runner)
OnProgress = Callable[[int, int, int, float, int, Runner], None]

SENSITIVITY_METHODS = ("sobol", "morris")
MORRIS_LEVELS = 4
BATCH = 512  # samples handed to the runner at a time: progress, and a kill loses little
MAX_SIMULATIONS = 10_000_000  # a plan's most: 10 million designs take 80 bytes x D to sample, days to simulate


def simulations(plan: Plan, variables: int) -> int:
    """How many designs the plan samples, computed without sampling them."""
    if plan.kind == "doe":
        return doe.simulations(plan, variables)
    return plan.samples * (variables + 2 if plan.method == "sobol" else variables + 1)


def check_plan(plan: Plan, variables: int) -> None:
    methods = SENSITIVITY_METHODS if plan.kind == "sensitivity" else doe.METHODS
    problems = []
    if plan.method not in methods:
        problems.append(f"--method {plan.method}: one of {', '.join(methods)}")
    if plan.samples < 2:
        problems.append(f"--samples {plan.samples}: at least 2")
    elif plan.kind == "sensitivity" and plan.method == "sobol" and plan.samples & (plan.samples - 1):
        low = 1 << (plan.samples.bit_length() - 1)
        problems.append(f"--samples {plan.samples}: Saltelli's scheme needs a power of 2 "
                        f"(e.g. {low} or {2 * low})")
    if plan.seed < 0:
        problems.append(f"--seed {plan.seed}: must be >= 0")
    if not problems and (n := simulations(plan, variables)) > MAX_SIMULATIONS:
        problems.append(f"--samples {plan.samples}: {plan.method} over {variables} variables is {n:,} simulations, "
                        f"more than the {MAX_SIMULATIONS:,} cosim-opt samples at once; lower --samples")
    if problems:
        raise StudyError(problems)


def discrete_problems(study: Study, plan: Plan) -> list[str]:
    """Morris refuses discrete design variables: its elementary effects divide by the trajectory's
    step, which rounding changes (a boolean's step of 1/3 of the box would round to 0 or 1).
    Saltelli's Sobol' indices stay right: they read only the outputs, and sampling a discrete
    variable over its box widened by half a step, then rounding, makes its values equally likely
    and independent of the others, which is all the estimator assumes."""
    discrete = [d.parameter for d in study.design_variables if d.discrete]
    if plan.kind == "sensitivity" and plan.method == "morris" and discrete:
        return [f"--method morris: its elementary effects need continuous variables and {', '.join(discrete)} "
                "take whole numbers only; use --method sobol (Sobol' indices hold for discrete variables)"]
    return []


def salib_problem(study: Study) -> dict[str, Any]:
    """SALib's problem: the design variables over their sampling box (study.sampling_box)."""
    low, high = study.sampling_box()
    return {"num_vars": len(study.design_variables), "names": [d.parameter for d in study.design_variables],
            "bounds": [[lo, hi] for lo, hi in zip(low.tolist(), high.tolist())]}


def sample(study: Study, plan: Plan) -> np.ndarray:
    """The plan's design matrix (deterministic given the seed: a resume draws the same), every
    discrete variable rounded to its whole values."""
    if plan.kind == "doe":
        return doe.sample(study, plan)
    if plan.method == "sobol":
        from SALib.sample import sobol
        return study.on_grid(sobol.sample(salib_problem(study), plan.samples, calc_second_order=False,
                                          seed=plan.seed))
    from SALib.sample import morris
    return np.asarray(morris.sample(salib_problem(study), plan.samples, num_levels=MORRIS_LEVELS, seed=plan.seed))


def block_size(study: Study, plan: Plan) -> int:
    """Rows that belong together: a Saltelli base sample (D + 2 rows) or a Morris trajectory
    (D + 1); a failed row takes its block out of the analysis. 1 for a DOE."""
    d = len(study.design_variables)
    if plan.kind != "sensitivity":
        return 1
    return d + 2 if plan.method == "sobol" else d + 1


def output_names(study: Study) -> list[str]:
    return [o.name for o in study.objectives] + [c.name for c in study.constraints]


def values_of(evaluations: list[Evaluation]) -> np.ndarray:
    """Objectives then constraints' worst values, one row per evaluation (NaN if it failed)."""
    return np.array([np.concatenate([e.f, e.c]) for e in evaluations])


def indices(study: Study, plan: Plan, X: np.ndarray, Y: np.ndarray) -> list[dict[str, Any]]:
    """Rows of sensitivity.csv, for every output, from the complete blocks of (X, Y)."""
    from SALib.analyze import morris, sobol
    problem = salib_problem(study)
    rows = []
    for j, name in enumerate(output_names(study)):
        y = Y[:, j]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a constant output gives 0/0 indices: NaN, said below
            if plan.method == "sobol":
                r = sobol.analyze(problem, y, calc_second_order=False, seed=plan.seed)
                for k, variable in enumerate(problem["names"]):
                    rows.append({"output": name, "variable": variable, "S1": r["S1"][k], "S1_conf": r["S1_conf"][k],
                                 "ST": r["ST"][k], "ST_conf": r["ST_conf"][k]})
            else:
                r = morris.analyze(problem, X, y, num_levels=MORRIS_LEVELS, seed=plan.seed)
                for k, variable in enumerate(problem["names"]):
                    rows.append({"output": name, "variable": variable, "mu_star": r["mu_star"][k],
                                 "mu_star_conf": r["mu_star_conf"][k], "sigma": r["sigma"][k]})
    return rows


def complete_blocks(evaluations: list[Evaluation], size: int) -> np.ndarray:
    """Row indices of the blocks in which every design simulated."""
    ok = np.array([e.ok for e in evaluations]).reshape(-1, size)
    keep = np.flatnonzero(ok.all(axis=1))
    return (keep[:, None] * size + np.arange(size)).ravel()


# -- running an analysis ------------------------------------------------------------------
@dataclass(frozen=True)
class Outcome:
    run_dir: Path
    kind: str  # "sensitivity" or "doe"
    simulated: int  # in this session
    failed: int
    left_out: int  # rows left out of the analysis with their blocks
    table: str  # a summary, for the terminal


def start(kind: str, study: Study, fmu: str | Path, plan: Plan, out: str | Path | None, *,
          workers: int | None = None, dask: str | None = None,
          on_progress: OnProgress | None = None) -> Outcome:
    """A new analysis: everything checked before anything is written, then sampled and simulated."""
    check_plan(plan, len(study.design_variables))
    if discrete_problems(study, plan):
        raise StudyError(discrete_problems(study, plan))
    fmu = Path(fmu).absolute()
    n_workers = worker_count(study, workers)
    with Evaluator.open(study, fmu) as evaluator:
        X = sample(study, plan)
        with new_run(study, fmu, evaluator, out, kind, n_workers, dask, kind=kind, plan=plan,
                     seed=plan.seed) as (run_dir, store, resolved, runner), resumable(run_dir):
            return _execute(run_dir, store, resolved, plan, X, runner, on_progress)


def is_analysis(run_dir: str | Path) -> bool:
    """Does this run directory hold a sensitivity analysis or a DOE (not an optimisation)?"""
    store = RunStore(run_dir)
    try:
        return store.meta().kind in ("sensitivity", "doe")
    finally:
        store.close()


def resume(run_dir: str | Path, *, fmu: str | Path | None = None, workers: int | None = None,
           dask: str | None = None, on_progress: OnProgress | None = None) -> Outcome:
    """Continue an analysis from its store, simulating only what it lacks."""
    with opened_run(run_dir, "resume", fmu, write=True) as run, resumable(run.run_dir):
        plan = _plan(run.run_dir, run.meta.plan)
        X = sample(run.study, plan)
        with Evaluator.open(run.study, run.fmu) as evaluator:
            runner = robust_runner(make_runner(run.study, run.fmu, workers=worker_count(run.study, workers),
                                               dask=dask or run.study.execution.dask,
                                               timeout_s=run.study.execution.timeout_s, evaluator=evaluator),
                                   run.study, run.store.samples)
            try:
                return _execute(run.run_dir, run.store, run.study, plan, X, runner, on_progress)
            finally:
                runner.close()


def rebuild(run_dir: str | Path, *, fmu: str | Path | None = None, out: str | Path | None = None) -> Outcome:
    """`cosim-opt report`: the analysis' outputs again from its store (which must hold every
    sample), into the run directory or `out`; the store is only read."""
    with opened_run(run_dir, "report", fmu, out=Path(out) if out else None) as run:
        plan = _plan(run.run_dir, run.meta.plan)
        X = sample(run.study, plan)
        known = run.store.known(X)
        if len(known) < len(X):
            raise CosimOptError(f"{run.run_dir} is not complete: cosim-opt resume {run.run_dir} simulates the rest")
        return write_outputs(Path(out).absolute() if out else run.run_dir, run.study, plan, X,
                             [known[i] for i in range(len(X))], simulated=0)


def _plan(run_dir: Path, plan: Plan | None) -> Plan:
    if plan is None:
        raise CosimOptError(f"{run_dir / 'run.sqlite'} is damaged: its plan (meta 'plan') is gone; the samples "
                            "cannot be drawn again without it")
    return plan


def _execute(run_dir: Path, store: RunStore, study: Study, plan: Plan, X: np.ndarray, runner: Runner,
             on_progress: OnProgress | None) -> Outcome:
    store.mark_running()
    store.set_meta(loop=runner.loop_info)
    t0 = time.perf_counter()
    complete: list[Evaluation] = []
    simulated = 0
    try:
        for start in range(0, len(X), BATCH):
            batch, simulated_now = evaluate_missing(store, runner, X[start:start + BATCH], 0)
            complete += batch
            simulated += simulated_now
            if on_progress is not None and simulated_now:
                failed = sum(1 for e in complete if not e.ok)
                on_progress(len(complete), len(X), simulated, time.perf_counter() - t0, failed, runner)
    except BaseException:
        store.set_meta(state="interrupted")
        raise
    outcome = write_outputs(run_dir, study, plan, X, complete, simulated=simulated)
    store.set_meta(state="finished", finished=timestamp())
    return outcome


# -- outputs ------------------------------------------------------------------------------
def write_outputs(run_dir: Path, study: Study, plan: Plan, X: np.ndarray, evaluations: list[Evaluation],
                  simulated: int) -> Outcome:
    from cosim_opt.outputs import figures as plots
    names = output_names(study)
    Y = values_of(evaluations)
    failed = sum(1 for e in evaluations if not e.ok)
    units = {o.name: o.unit for o in study.objectives} | {c.name: c.unit for c in study.constraints}
    variables = [d.parameter for d in study.design_variables]
    figures = {"main_effects.png": plots.main_effects(
        X, Y, variables, [f"{n} [{units[n]}]" if units[n] else n for n in names],
        f"{study.name}: each output against each variable over the {len(X)} samples")}
    left_out = 0
    table = ""
    if plan.kind == "doe":
        write_atomic(run_dir / "doe.csv", doe.csv_text(study, names, X, evaluations))
        table = f"{len(X)} designs ({plan.method}), {failed} failed; doe.csv holds every one"
    else:
        keep = complete_blocks(evaluations, block_size(study, plan))
        left_out = len(X) - len(keep)
        if len(keep) == 0:
            raise StudyError([f"every {block_size(study, plan)}-sample block holds a failed design: "
                              "nothing to analyse (see the failures in run.sqlite)"])
        rows = indices(study, plan, X[keep], Y[keep])
        columns = (["output", "variable", "S1", "S1_conf", "ST", "ST_conf"] if plan.method == "sobol"
                   else ["output", "variable", "mu_star", "mu_star_conf", "sigma"])
        f = io.StringIO(newline="")
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(float(v)) if not isinstance(v, str) else v) for k, v in r.items()})
        write_atomic(run_dir / "sensitivity.csv", f.getvalue())
        key, conf = ("ST", "ST_conf") if plan.method == "sobol" else ("mu_star", "mu_star_conf")
        first = ("S1", "S1_conf") if plan.method == "sobol" else None
        for name in names:
            mine = [r for r in rows if r["output"] == name]
            figures[f"sensitivity_{name}.png"] = plots.sensitivity_bars(
                [r["variable"] for r in mine], [r[key] for r in mine], [r[conf] for r in mine],
                [r[first[0]] for r in mine] if first else None, [r[first[1]] for r in mine] if first else None,
                key, f"{study.name}: {name}, {plan.method} ({len(keep)} of {len(X)} samples)")
        table = _summary(rows, names, key)
    for file, fig in figures.items():
        plots.save(fig, run_dir / file)
    _write_html(run_dir, study, plan, table, list(figures), len(X), failed, left_out)
    return Outcome(run_dir, plan.kind, simulated, failed, left_out, table)


def _summary(rows: list[dict[str, Any]], names: list[str], key: str) -> str:
    variables = list(dict.fromkeys(r["variable"] for r in rows))
    lines = [f"| {key} | " + " | ".join(variables) + " |", "|" + "---|" * (len(variables) + 1)]
    for name in names:
        values = {r["variable"]: r[key] for r in rows if r["output"] == name}
        lines.append(f"| {name} | " + " | ".join(f"{values[v]:.3f}" for v in variables) + " |")
    return "\n".join(lines)


def _write_html(run_dir: Path, study: Study, plan: Plan, table: str, figures: list[str], n: int, failed: int,
                left_out: int) -> None:
    what = "Design of experiments" if plan.kind == "doe" else "Global sensitivity analysis"
    note = (f"{n} samples ({plan.method}, seed {plan.seed}); {failed} failed"
            + (f", {left_out} samples left out of the analysis with their blocks" if left_out else ""))
    body = (f"<h1>{html.escape(what)}: study “{html.escape(study.name)}”</h1>\n<p>{html.escape(note)}.</p>\n"
            f"<h2>Sensitivity</h2>\n{page.tables_html(table) if plan.kind != 'doe' else '<p>See doe.csv.</p>'}\n"
            f"<h2>Figures</h2>{page.figures_html(run_dir, figures)}")
    page.write_page(run_dir / "report.html", f"cosim-opt {what.lower()}: {study.name}", body)
