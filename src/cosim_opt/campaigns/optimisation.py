"""An optimisation campaign: start one, resume one, rebuild its outputs from the store.

The lifecycle (run directory, lock, store, checks) is campaigns.rundir's; this module adds the
optimiser's settings, the ask/tell loop and the outputs of a front.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from cosim_opt.campaigns.rundir import new_run, opened_run, recorded_study, timestamp, worker_count
from cosim_opt.campaigns.store import DATABASE, RunStore, failure_lines
from cosim_opt.errors import AllDesignsFailed, CosimOptError, StudyError
from cosim_opt.execution import make_runner
from cosim_opt.execution.collector import collector_for_a_run
from cosim_opt.execution.robust import band_names, robust_runner, sampled, sampled_responses
from cosim_opt.execution.local import SerialRunner
from cosim_opt.execution.protocol import DesignResponses, Runner, simulated_responses
from cosim_opt.execution.termination import resumable
from cosim_opt.optimisers import asynchronous
from cosim_opt.optimisers.algorithms import NAMES as ALGORITHMS, evolves_population, problems_with, \
    proposes_generations, streams_only
from cosim_opt.optimisers.loop import Result, optimise, result_set
from cosim_opt.optimisers.settings import Settings, batch_size_for
from cosim_opt.outputs import drawing, export, report
from cosim_opt.problem.evaluator import Evaluator, case_outputs, grid_of
from cosim_opt.problem.records import Evaluation, Generation
from cosim_opt.problem.names import suggest
from cosim_opt.problem.study import Study
from cosim_opt.problem.study_file import write_study

OnStart = Callable[[Path, Runner], None]
OnGeneration = Callable[[Generation, Settings], None]


@dataclass(frozen=True)
class RunOutcome:
    run_dir: Path
    result: Result
    summary: str  # the Table-2 markdown
    failures: list[tuple[str, str, int]]


def check_settings(settings: Settings, study: Study | None = None) -> None:
    problems = []
    if settings.seed < 0:
        problems.append(f"seed = {settings.seed}: must be an integer >= 0")
    if settings.pop_size < 2:
        problems.append(f"pop_size = {settings.pop_size}: the optimisers need a population of at least 2")
    if settings.algorithm not in ALGORITHMS:
        problems.append(f"algorithm = {settings.algorithm!r}{suggest(settings.algorithm, ALGORITHMS)}: "
                        f"choose one of {', '.join(ALGORITHMS)} ([optimiser] algorithm or --algorithm)")
    if settings.max_evaluations is not None and settings.max_evaluations < 1:
        problems.append(f"max_evaluations = {settings.max_evaluations}: must be an integer >= 1")
    elif evolves_population(settings.algorithm) and \
            (settings.max_evaluations or settings.pop_size) < settings.pop_size:
        problems.append(f"max_evaluations = {settings.max_evaluations} is less than one generation of "
                        f"{settings.algorithm} ({settings.pop_size} designs): raise it, lower --pop-size, "
                        "or use --algorithm surrogate")
    if streams_only(settings.algorithm) and settings.confidence:
        problems.append(f"confidence is the surrogate's: {settings.algorithm} has no model (leave it out)")
    if settings.batch_size is not None and settings.batch_size < 1:
        problems.append(f"batch_size = {settings.batch_size}: must be an integer >= 1")
    if not (settings.confidence >= 0 and np.isfinite(settings.confidence)):
        problems.append(f"confidence = {settings.confidence}: must be a number >= 0 (0: the models' mean)")
    if proposes_generations(settings.algorithm) and (settings.batch_size is not None or settings.confidence):
        problems.append(f"batch_size and confidence are the surrogate's: {settings.algorithm} proposes whole "
                        "generations (use --algorithm surrogate, or leave them out)")
    if settings.initial_designs < 2:
        problems.append(f"initial_designs = {settings.initial_designs}: the surrogate needs at least 2 to start")
    problems += problems_with(settings, study)
    if problems:
        raise StudyError(problems)


def start(study: Study, fmu: str | Path, settings: Settings, out: str | Path | None = None, *,
          workers: int | None = None, dask: str | None = None,
          on_start: OnStart | None = None, on_generation: OnGeneration | None = None) -> RunOutcome:
    """A new run: check everything, then create the run directory and go."""
    fmu = Path(fmu).absolute()
    check_settings(settings, study)
    n_workers = worker_count(study, workers)
    # the run's one FMU instance in this process: every problem of the study is found opening it,
    # before anything is written; it then serves a serial run and the report
    with Evaluator.open(study, fmu) as evaluator, \
            new_run(study, fmu, evaluator, out, "run", n_workers, dask, seed=settings.seed,
                    settings=settings) as (run_dir, store, resolved, runner), resumable(run_dir):
        if not proposes_generations(settings.algorithm) and settings.batch_size is None:
            # two designs per worker the runner has (a Dask cluster's too); recorded, so a resume
            # elsewhere proposes the same batches
            settings = dataclasses.replace(settings, batch_size=batch_size_for(runner.live_workers))
            store.set_meta(settings=settings)
        return _execute(run_dir, store, resolved, evaluator, settings, runner, on_start, on_generation)


def resume(run_dir: str | Path, *, fmu: str | Path | None = None, study: Study | None = None,
           workers: int | None = None, dask: str | None = None,
           on_start: OnStart | None = None, on_generation: OnGeneration | None = None) -> RunOutcome:
    """Continue a run from its store; refuses another FMU, another road file or another study."""
    with opened_run(run_dir, "resume", fmu, expected=study, write=True) as run, resumable(run.run_dir):
        settings = run.meta.settings or Settings()
        if run.meta.state == "finished":  # nothing to simulate: just derive the outputs again
            result = Result(run_result(run.study, run.store, settings.pop_size), run.store.history(),
                            run.meta.converged, 0.0, 0.0, 0)
            with Evaluator.open(run.study, run.fmu) as evaluator:
                summary = write_outputs(run.run_dir, run.store, run.study, evaluator,
                                        robust_runner(SerialRunner(run.study, run.fmu, evaluator), run.study), result)
            return RunOutcome(run.run_dir, result, summary, run.store.failures())
        n_workers = worker_count(run.study, workers)
        with Evaluator.open(run.study, run.fmu) as evaluator:
            runner = robust_runner(make_runner(run.study, run.fmu, workers=n_workers, dask=dask or run.study.execution.dask,
                                               timeout_s=run.study.execution.timeout_s, evaluator=evaluator),
                                   run.study, run.store.samples)
            try:
                return _execute(run.run_dir, run.store, run.study, evaluator, settings, runner, on_start,
                                on_generation)
            finally:
                runner.close()


def rebuild(run_dir: str | Path, fmu: str | Path | None = None, out: str | Path | None = None) -> str:
    """`cosim-opt report`: derive every output again from the store (never writing into it), into
    the run directory or `out`."""
    def has_a_generation(store: RunStore) -> None:
        if store.generation_count() == 0:
            n = store.evaluation_count()
            if n:
                raise CosimOptError(f"{store.run_dir} holds {n} evaluations but no generation record (its "
                                    f"generations table is empty: damaged, or killed in generation 1); "
                                    f"cosim-opt resume {store.run_dir} re-runs the optimiser over the stored "
                                    "evaluations without simulating them again")
            raise CosimOptError(f"{store.run_dir} has no finished generation yet: nothing to report "
                                f"(cosim-opt resume {store.run_dir} continues it)")

    with opened_run(run_dir, "report", fmu, out=Path(out) if out else None, check=has_a_generation) as run:
        target = Path(out).absolute() if out else run.run_dir
        if target != run.run_dir:
            write_study(run.study, target / "study.toml")  # the outputs say what they are of
        with Evaluator.open(run.study, run.fmu) as evaluator:
            return write_outputs(target, run.store, run.study, evaluator,
                                 robust_runner(SerialRunner(run.study, run.fmu, evaluator), run.study))


def front_rows(run_dir: str | Path) -> list[dict[str, str | float]]:
    """The run's front as its pareto.csv holds it, one dict per design, best trade-off first:
    "label" (the design's picks: "A", "C;E", or "" for none), then each design variable,
    objective, normalised objective ("J1_norm"), "norm_Jbar" and constraint, as numbers.
    Raises CosimOptError for a directory that is no run, or a pareto.csv missing or damaged."""
    run_dir = Path(run_dir).absolute()
    study = recorded_study(run_dir)
    path, rebuild_with = run_dir / "pareto.csv", f"cosim_opt.rebuild({str(run_dir)!r}) or cosim-opt report {run_dir}"
    rows: list[dict[str, str | float]] = []
    for number, row in enumerate(export.pareto_rows(path, study, rebuild_with)):
        try:
            rows.append({column: text if column == "label" else float(text) for column, text in row.items()})
        except ValueError:
            raise CosimOptError(f"{path} is damaged: row {number} (line {number + 2}) holds a cell that is not a "
                                f"number; rebuild it with {rebuild_with}") from None
    return rows


def _execute(run_dir: Path, store: RunStore, study: Study, evaluator: Evaluator, settings: Settings,
             runner: Runner, on_start: OnStart | None, on_generation: OnGeneration | None) -> RunOutcome:
    store.mark_running()
    store.set_meta(loop=runner.loop_info)
    with collector_for_a_run():
        try:
            if on_start is not None:
                on_start(run_dir, runner)
            run = asynchronous.optimise if asynchronous.applies(settings, store) else optimise
            result = run(study, runner, settings, store, on_generation=on_generation)
        except BaseException as error:
            try:
                store.set_meta(state="interrupted")
            except CosimOptError:
                pass  # the store cannot be written (a full disk): the original error says so
            if isinstance(error, AllDesignsFailed):
                raise AllDesignsFailed(f"{error}\n" + failure_lines(store.failures())) from None
            raise
        store.set_meta(converged=result.converged, finished=timestamp(),
                       result={"evaluations": store.evaluations_mark(), "size": settings.pop_size,
                               "designs": [e.x.tolist() for e in result.front]})
        summary = write_outputs(run_dir, store, study, evaluator, runner, result, state="finished")
    store.set_meta(state="finished")  # only now: a kill while reporting leaves a run to resume
    return RunOutcome(run_dir, result, summary, store.failures())


def run_result(study: Study, store: RunStore, size: int) -> list[Evaluation]:
    """The run's result (optimisers.loop.result_set): the members recorded as it finished while
    the store holds the same evaluations, none added, deleted or edited (a report then reads 120
    rows, not every evaluation: seconds at the paper's 24,000), else found anew from them all."""
    recorded = store.meta().result
    if recorded and recorded.get("evaluations") == store.evaluations_mark() and recorded.get("size") == size:
        X = np.array(recorded["designs"], dtype=float).reshape(len(recorded["designs"]), -1)
        found = store.known(X)
        if len(found) == len(X):
            return [found[i] for i in range(len(X))]
    return result_set(study, store, size)


def write_outputs(run_dir: Path, store: RunStore, study: Study, evaluator: Evaluator, runner: Runner,
                  result: Result | None = None, state: str | None = None) -> str:
    """pareto.csv, the summary, history, figures and provenance, all from the store; each
    file is written whole or not at all. The time responses the store lacks are simulated on
    `runner` (and stored, if the store is writable)."""
    t0 = time.perf_counter()
    drawing.start()  # the drawing processes' matplotlib is imported meanwhile
    meta = store.meta()
    settings = meta.settings or Settings()
    members = result.front if result is not None else run_result(study, store, settings.pop_size)
    if not members:
        raise CosimOptError(_no_front_message(run_dir, study, store.evaluations()))
    front = report.Front.of(np.array([e.x for e in members]), np.array([e.f for e in members]),
                            np.array([e.c for e in members]).reshape(len(members), -1),
                            np.array([e.g for e in members]).reshape(len(members), -1),
                            minimisation_view=study.minimisation_view,
                            errors=None if study.robust is None else np.array([[*e.f_se, *e.c_se] for e in members]))
    reference_x = evaluator.reference_design
    reference = evaluator.evaluate(reference_x, keep_responses=True)
    if study.robust is not None and reference.ok:  # its statistics, as the front's; its responses the nominal world's
        reference = dataclasses.replace(sampled(evaluator, reference_x, journal=store.samples, keep=store.writable)[0],
                                        responses=reference.responses)
    if not reference.ok:
        raise CosimOptError(f"the reference design (the FMU's start values) fails: {reference.error}")
    if store.writable and reference.responses is not None and study.robust is None:  # not once more on a worker
        store.add_responses(reference_x, reference.responses, case_outputs(study))
    # every front design's time responses (a robust run's: their bands), stored once (the explorer
    # shows them all, the figures E's)
    explorer_responses = front_responses(store, runner, evaluator, np.vstack([front.X, reference_x]))
    responses = {case: {"times": r["times"], "trade_off": r["designs"][front.picks.trade_off],
                        "reference": r["reference"],
                        **({"trade_off_band": r["bands"][front.picks.trade_off], "samples": r["samples"]}
                           if "bands" in r else {})}
                 for case, r in explorer_responses["cases"].items()}
    outputs = list(dict.fromkeys(n for case in evaluator.cases for n in evaluator.outputs_of(case.name)))
    units, descriptions = evaluator.describe(outputs)
    history = store.history()
    pareto_text = report.write_pareto_csv(run_dir / "pareto.csv", study, front)
    summary = report.write_summary(run_dir, study, report.summary_rows(study, front, reference_x, reference))
    report.write_history(run_dir / "history.csv", study, history)
    figures = report.write_figures(run_dir, study, front, history, responses, units, descriptions)
    extra: dict[str, Any] = {}
    if result is not None:
        extra = {"seconds_this_session": round(result.seconds, 2),
                 "seconds_evaluating": round(result.evaluation_seconds, 2),
                 "simulated_this_session": result.simulated}
    failures = store.failures()
    provenance = {
        "fmu": meta.fmu, "fmu_sha256": meta.fmu_sha256, "road_sha256": meta.road_sha256, "fmu_guid": meta.fmu_guid,
        "seed": meta.seed, "settings": dataclasses.asdict(settings), "versions": meta.versions,
        "started": meta.started, "finished": meta.finished, "state": meta.state, "converged": meta.converged,
        "study": study.name, "generations": len(history), "evaluations": store.evaluation_count(),
        "population": settings.pop_size, "loop": meta.loop,
        "seconds": round(history[-1].seconds, 2) if history else 0.0,
        "failed": sum(n for _, _, n in failures), "front_size": len(members), **extra}
    if state is not None:
        provenance["state"] = state
    explorer = report.explorer_html(study, front, pareto_text, explorer_responses, units)
    report.write_html(run_dir, study, summary, provenance, failures, figures, report.constraints_html(study, front),
                      explorer)
    provenance["seconds_reporting"] = round(time.perf_counter() - t0, 2)
    report.write_json(run_dir / "provenance.json", provenance)
    return summary


def front_responses(store: RunStore, runner: Runner, evaluator: Evaluator, X: np.ndarray) -> dict[str, Any]:
    """The time responses of the front designs (X's rows but the last) and of the reference
    design (the last), per load case, for the explorer: those the store holds, the others
    simulated on the runner's workers, each stored as it arrives (a writable store then drops
    those of designs no longer on the front: it holds one front's).

    A robust study's are their bands over the samples (the runner a RobustRunner: execution.robust),
    stored as their rows (band_names): "designs" and "reference" hold the medians, "bands" each
    front design's {output: (5 %, 95 %)}, "samples" their number."""
    study = evaluator.study
    plain = case_outputs(study)
    outputs = plain if study.robust is None else {case: band_names(names) for case, names in plain.items()}
    simulated = simulated_responses if study.robust is None else sampled_responses
    found: dict[int, DesignResponses] = store.responses(X, outputs)
    missing = [i for i in range(len(X)) if i not in found]

    def keep(i: int, responses: DesignResponses) -> None:
        found[i] = responses
        if store.writable:
            store.add_responses(X[i], responses, outputs)

    if missing:
        runner.responses(X[missing], lambda j, responses: None if responses is None else keep(missing[j], responses))
    for i in missing:
        if i not in found:  # lost on a worker (a timeout): once more here, where its error is seen
            keep(i, simulated(evaluator, X[i]))
    if store.writable:
        store.keep_responses(X)
    cases: dict[str, dict[str, Any]] = {}
    for case in evaluator.cases:
        names, k = plain[case.name], len(plain[case.name])
        series = [dict(zip(names, found[i][case.name][:k])) for i in range(len(X))]
        cases[case.name] = {"times": grid_of(case).output_times, "outputs": names,
                            "designs": series[:-1], "reference": series[-1]}
        if study.robust is not None:  # rows: the medians, the 5 % and the 95 % percentiles
            cases[case.name]["bands"] = [{name: (found[i][case.name][k + j], found[i][case.name][2 * k + j])
                                          for j, name in enumerate(names)} for i in range(len(X) - 1)]
            cases[case.name]["samples"] = study.robust.samples
    return {"cases": cases}


def _no_front_message(run_dir: Path, study: Study, evaluations: list[Evaluation]) -> str:
    simulated = [e for e in evaluations if e.ok]
    if not simulated:
        return f"no design of the run simulated successfully; see the failures in {run_dir / DATABASE}"
    closest = sorted(simulated, key=lambda e: float(np.sum(np.maximum(e.g, 0))))[:5]
    lines = [f"no design of the run meets every constraint; the least violating "
             f"(of {len(simulated)} simulated):"]
    for e in closest:
        values = ", ".join(f"{c.name} = {v:.4g}{(' ' + c.unit) if c.unit else ''} "
                           f"({'upper ' + format(c.upper, 'g') if c.upper is not None else ''}"
                           f"{' ' if c.upper is not None and c.lower is not None else ''}"
                           f"{'lower ' + format(c.lower, 'g') if c.lower is not None else ''})"
                           for c, v in zip(study.constraints, e.c))
        design = ", ".join(f"{d.parameter}={v:.6g}" for d, v in zip(study.design_variables, e.x))
        lines.append(f"  {design}: {values}")
    lines.append("loosen the constraints or widen the design variables' bounds, then run again")
    return "\n".join(lines)


