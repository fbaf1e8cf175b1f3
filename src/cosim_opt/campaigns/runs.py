"""Runs: start one, resume one, rebuild its outputs from the store, list them.

Every command that touches a run directory holds its lock (store.RunLock) from start to
end; everything that can be checked (the study against the FMU, the road, the settings,
the runner) is checked before anything is written.
"""
from __future__ import annotations

import contextlib
import dataclasses
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from cosim_opt.outputs import report
from cosim_opt.errors import AllDesignsFailed, CosimOptError, StudyError
from cosim_opt.problem.evaluator import Evaluator, grid_of
from cosim_opt.files import sha256_of
from cosim_opt.optimisers.algorithms import NAMES as ALGORITHMS, problems_with, proposes_generations
from cosim_opt.optimisers.loop import Result, optimise, result_set
from cosim_opt.optimisers.settings import Settings, batch_size_for
from cosim_opt.execution import make_runner
from cosim_opt.execution.protocol import evaluate_missing
from cosim_opt.campaigns.store import DATABASE, LOCK, RunLock, RunStore
from cosim_opt.problem.names import suggest
from cosim_opt.problem.study import Study, study_from_dict, write_study

MAX_WORKERS_PER_CPU = 4


@dataclass(frozen=True)
class RunOutcome:
    run_dir: Path
    result: Result
    summary: str  # the Table-2 markdown
    failures: list[tuple[str, str, int]]


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def default_run_dir(study: Study, suffix: str = "") -> Path:
    return Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}-{study.name}{suffix}"


def _stillborn(run_dir: Path) -> bool:
    """A run killed while starting: a store with no evaluation and no generation."""
    try:
        store = RunStore(run_dir)
    except CosimOptError:
        return not (run_dir / DATABASE).exists() or (run_dir / DATABASE).stat().st_size == 0
    try:
        return store.evaluation_count() == 0 and store.last_algorithm() is None
    except CosimOptError:
        return False
    finally:
        store.close()


_STARTUP_FILES = {DATABASE, f"{DATABASE}-wal", f"{DATABASE}-shm", "study.toml", LOCK}


def check_run_dir(run_dir: Path) -> None:
    """Refuse an output directory that holds anything but a run killed while starting."""
    try:
        _check_run_dir(run_dir)
    except OSError as e:
        raise CosimOptError(f"--out {run_dir}: {e.strerror}; choose another --out") from None


def _check_run_dir(run_dir: Path) -> None:
    if not run_dir.exists():
        return
    if not run_dir.is_dir():
        raise CosimOptError(f"--out {run_dir} is a file, not a directory: choose another --out")
    names = {p.name for p in run_dir.iterdir()}
    if not names:
        return
    if names <= _STARTUP_FILES and _stillborn(run_dir):
        return  # nothing was simulated: it may be started again
    what = "another run" if DATABASE in names else "other files"
    raise CosimOptError(f"output directory {run_dir} exists and holds {what}: choose another --out")


def _make_dir(run_dir: Path) -> None:
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CosimOptError(f"cannot create the run directory {run_dir}: {e.strerror}; "
                            "choose another --out") from None


def _workers(study: Study, workers: int | None) -> int:
    n = workers if workers is not None else study.execution.workers
    if n is None:
        return os.cpu_count() or 1
    cap = MAX_WORKERS_PER_CPU * (os.cpu_count() or 1)
    if n > cap:
        raise StudyError([f"{n} workers on a machine with {os.cpu_count()} CPUs: at most {cap} "
                          f"({MAX_WORKERS_PER_CPU} per CPU); more only queue for the CPUs and cost memory"])
    return n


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
    elif proposes_generations(settings.algorithm) and \
            (settings.max_evaluations or settings.pop_size) < settings.pop_size:
        problems.append(f"max_evaluations = {settings.max_evaluations} is less than one generation of "
                        f"{settings.algorithm} ({settings.pop_size} designs): raise it, lower --pop-size, "
                        "or use --algorithm surrogate")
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


def road_file(study: Study) -> Path | None:
    return Path(study.road.csv_path) if study.road.kind == "csv" and study.road.csv_path else None


def start(study: Study, fmu: str | Path, settings: Settings, out: str | Path | None = None, *,
          workers: int | None = None, dask: str | None = None,
          on_start: Callable | None = None, on_generation: Callable | None = None) -> RunOutcome:
    """A new run: check everything, then create the run directory and go."""
    fmu = Path(fmu).absolute()
    check_settings(settings, study)
    n_workers = _workers(study, workers)
    # the run's one FMU instance in this process: every problem of the study is found opening it,
    # before anything is written; it then serves a serial run and the report
    with Evaluator(study, fmu) as evaluator, \
            new_run(study, fmu, evaluator, out, "run", n_workers, dask, seed=settings.seed,
                    settings=asdict(settings)) as (run_dir, store, resolved, runner):
        if settings.algorithm == "surrogate" and settings.batch_size is None:
            # two designs per worker the runner has (a Dask cluster's too); recorded, so a resume
            # elsewhere proposes the same batches
            settings = dataclasses.replace(settings, batch_size=batch_size_for(runner.live_workers))
            store.set_meta(settings=asdict(settings))
        return _execute(run_dir, store, resolved, evaluator, settings, runner, on_start, on_generation)


@contextlib.contextmanager
def new_run(study: Study, fmu: Path, evaluator: Evaluator, out: str | Path | None, command: str, workers: int,
            dask: str | None, suffix: str = "", **meta) -> Iterator[tuple[Path, RunStore, Study, Any]]:
    """A fresh run directory, locked by this process, its store holding the resolved study, the
    FMU's and road file's hashes and `meta`; with the runner. The directory is made only once the
    runner is up (a scheduler without workers, say, leaves nothing behind)."""
    run_dir = Path(out or default_run_dir(study, suffix)).absolute()
    check_run_dir(run_dir)
    runner = make_runner(study, fmu, workers=workers, dask=dask or study.execution.dask,
                         timeout_s=study.execution.timeout_s, evaluator=evaluator)
    try:
        _make_dir(run_dir)
        with RunLock(run_dir, command):
            check_run_dir(run_dir)  # again, now that no other process can start here
            for name in _STARTUP_FILES - {LOCK}:  # a run killed while starting: start it again
                (run_dir / name).unlink(missing_ok=True)
            resolved = dataclasses.replace(study, fmu=str(fmu))
            road = road_file(study)
            store = RunStore(run_dir, create=True)
            try:
                store.set_meta(study=resolved.to_dict(), fmu=str(fmu), fmu_sha256=sha256_of(fmu),
                               road_sha256=sha256_of(road) if road else None,
                               fmu_guid=evaluator.runner.model_description.guid,
                               versions=report.package_versions(), started=_now(), **meta)
                write_study(resolved, run_dir / "study.toml")
                yield run_dir, store, resolved, runner
            finally:
                store.close()
    finally:
        runner.close()


@contextlib.contextmanager
def opened_run(run_dir: str | Path, command: str, fmu: str | Path | None = None, expected: Study | None = None,
               check: Callable[[Path, RunStore], None] | None = None
               ) -> Iterator[tuple[Path, RunStore, dict, Study, Path]]:
    """An existing run directory, locked by this process: (run_dir, store, meta, recorded study,
    FMU path), the study checked against `expected`, then `check(run_dir, store)`, then the FMU
    and road file against their recorded hashes."""
    run_dir = Path(run_dir).absolute()
    RunStore(run_dir).close()  # is it a run at all, before a lock file is put into it
    with RunLock(run_dir, command):
        store = RunStore(run_dir)
        try:
            meta, recorded = _recorded(run_dir, store)
            if expected is not None and expected.problem() != recorded.problem():
                raise StudyError([f"the study differs from the one {run_dir} was run with "
                                  f"(see {run_dir / 'study.toml'}); resume with that study or start a new run"])
            if check is not None:
                check(run_dir, store)
            yield run_dir, store, meta, recorded, _checked_inputs(run_dir, meta, recorded, fmu)
        finally:
            store.close()


def _recorded(run_dir: Path, store: RunStore) -> tuple[dict, Study]:
    meta = store.meta()
    if "study" not in meta:
        raise CosimOptError(f"{run_dir} was stopped while starting and holds no evaluation: "
                            f"start it again with cosim-opt run --out {run_dir}")
    return meta, study_from_dict(meta["study"], source=str(run_dir / DATABASE))


def _checked_inputs(run_dir: Path, meta: dict, study: Study, fmu: str | Path | None) -> Path:
    """The run's FMU (or `fmu`, if it has the recorded hash), its road file unchanged."""
    path = Path(fmu or meta["fmu"]).absolute()
    if not path.is_file():
        raise CosimOptError(f"the run's FMU {path} is gone: pass --fmu with the same file")
    sha = sha256_of(path)
    if sha != meta["fmu_sha256"]:
        raise CosimOptError(f"{path} is not the FMU this run used (sha256 {sha[:12]}... != recorded "
                            f"{meta['fmu_sha256'][:12]}...): pass --fmu with the original FMU")
    road = road_file(study)
    if road is not None:
        if not road.is_file():
            raise CosimOptError(f"the run's road file {road} is gone; put it back to continue")
        if meta.get("road_sha256") and sha256_of(road) != meta["road_sha256"]:
            raise CosimOptError(f"the road file {road} changed since the run started (its sha256 differs "
                                "from the recorded one): restore it, or start a new run")
    return path


def resume(run_dir: str | Path, *, fmu: str | Path | None = None, study: Study | None = None,
           workers: int | None = None, dask: str | None = None,
           on_start: Callable | None = None, on_generation: Callable | None = None) -> RunOutcome:
    """Continue a run from its store; refuses another FMU, another road file or another study."""
    with opened_run(run_dir, "resume", fmu, study) as (run_dir, store, meta, recorded, fmu):
        settings = Settings(**meta["settings"])
        if meta.get("state") == "finished":  # nothing to simulate: just derive the outputs again
            result = Result(result_set(recorded, store, settings.pop_size), store.history(),
                            bool(meta.get("converged")), 0.0, 0.0, 0)
            with Evaluator(recorded, fmu) as evaluator:
                summary = write_outputs(run_dir, store, recorded, evaluator, result)
            return RunOutcome(run_dir, result, summary, store.failures())
        n_workers = _workers(recorded, workers)
        with Evaluator(recorded, fmu) as evaluator:
            runner = make_runner(recorded, fmu, workers=n_workers, dask=dask or recorded.execution.dask,
                                 timeout_s=recorded.execution.timeout_s, evaluator=evaluator)
            try:
                return _execute(run_dir, store, recorded, evaluator, settings, runner, on_start, on_generation)
            finally:
                runner.close()


def _execute(run_dir, store, study, evaluator, settings, runner, on_start, on_generation) -> RunOutcome:
    store.mark_running()
    try:
        if on_start is not None:
            on_start(run_dir, runner)
        result = optimise(study, runner, settings, store, on_generation=on_generation)
    except BaseException as error:
        try:
            store.set_meta(state="interrupted")
        except CosimOptError:
            pass  # the store cannot be written (a full disk): the original error says so
        if isinstance(error, AllDesignsFailed):
            raise AllDesignsFailed(f"{error}\n" + _failure_lines(store.failures())) from None
        raise
    store.set_meta(converged=result.converged, finished=_now())
    summary = write_outputs(run_dir, store, study, evaluator, result, state="finished")
    store.set_meta(state="finished")  # only now: a kill while reporting leaves a run to resume
    return RunOutcome(run_dir, result, summary, store.failures())


def _failure_lines(failures: list[tuple[str, str, int]]) -> str:
    return "\n".join(f"  {n:>5} x {status}: {reason}" for status, reason, n in failures[:8])


def write_outputs(run_dir: Path, store: RunStore, study: Study, evaluator: Evaluator,
                  result: Result | None = None, state: str | None = None) -> str:
    """pareto.csv, the summary, history, figures and provenance, all from the store; each
    file is written whole or not at all."""
    t0 = time.perf_counter()
    meta = store.meta()
    members = result_set(study, store, Settings(**meta["settings"]).pop_size)
    if not members:
        raise CosimOptError(_no_front_message(run_dir, study, store.evaluations()))
    front = report.Front.of(np.array([e.x for e in members]), np.array([e.f for e in members]),
                            np.array([e.c for e in members]).reshape(len(members), -1),
                            np.array([e.g for e in members]).reshape(len(members), -1),
                            minimisation_view=study.minimisation_view)
    reference_x = evaluator.reference_design
    reference = evaluator.evaluate(reference_x)
    if not reference.ok:
        raise CosimOptError(f"the reference design (the FMU's start values) fails: {reference.error}")
    # every front design's time responses, once: the explorer shows them all, the figures E's
    front_responses = _front_responses(evaluator, front.X)
    responses = {case: {"times": r["times"], "trade_off": r["designs"][front.picks.trade_off],
                        "reference": r["reference"]} for case, r in front_responses["cases"].items()}
    outputs = list(dict.fromkeys(n for case in evaluator.cases for n in evaluator.outputs_of(case.name)))
    units, descriptions = evaluator.describe(outputs)
    history = store.history()
    pareto_text = report.write_pareto_csv(run_dir / "pareto.csv", study, front)
    summary = report.write_summary(run_dir, study, report.summary_rows(study, front, reference_x, reference))
    report.write_history(run_dir / "history.csv", study, history)
    figures = report.write_figures(run_dir, study, front, history, responses, units, descriptions)
    extra = {}
    if result is not None:
        extra = {"seconds_this_session": round(result.seconds, 2),
                 "seconds_evaluating": round(result.evaluation_seconds, 2),
                 "simulated_this_session": result.simulated}
    failures = store.failures()
    provenance = {
        **{k: meta.get(k) for k in ("fmu", "fmu_sha256", "road_sha256", "fmu_guid", "seed", "settings",
                                    "versions", "started", "finished", "state", "converged")},
        "study": study.name, "generations": len(history), "evaluations": store.evaluation_count(),
        "seconds": round(history[-1].seconds, 2) if history else 0.0,
        "failed": sum(n for _, _, n in failures), "front_size": len(members), **extra}
    if state is not None:
        provenance["state"] = state
    explorer = report.explorer_html(study, front, pareto_text, front_responses, units)
    report.write_html(run_dir, study, summary, provenance, failures, figures, report.constraints_html(study, front),
                      explorer)
    provenance["seconds_reporting"] = round(time.perf_counter() - t0, 2)
    report.write_json(run_dir / "provenance.json", provenance)
    return summary


def _front_responses(evaluator: Evaluator, X: np.ndarray) -> dict:
    """Every front design's time responses and the reference design's, per load case, for the explorer."""
    cases = {}
    for case in evaluator.cases:
        outputs = evaluator.outputs_of(case.name)
        cases[case.name] = {"times": grid_of(case).output_times, "outputs": outputs,
                            "designs": [evaluator.response(x, outputs, case.name).outputs for x in X],
                            "reference": evaluator.response(evaluator.reference_design, outputs, case.name).outputs}
    return {"cases": cases}


def _no_front_message(run_dir: Path, study: Study, evaluations: list) -> str:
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


def recorded_study(run_dir: str | Path) -> Study:
    """The study a run was started with, from its store."""
    run_dir = Path(run_dir).absolute()
    store = RunStore(run_dir)
    try:
        return _recorded(run_dir, store)[1]
    finally:
        store.close()


def rebuild(run_dir: str | Path, fmu: str | Path | None = None) -> str:
    """`cosim-opt report`: derive every output again from the store (never writing into it)."""
    def has_a_generation(run_dir: Path, store: RunStore) -> None:
        if store.last_algorithm() is None:
            raise CosimOptError(f"{run_dir} has no finished generation yet: nothing to report "
                                f"(cosim-opt resume {run_dir} continues it)")

    with opened_run(run_dir, "report", fmu, check=has_a_generation) as (run_dir, store, meta, study, fmu):
        with Evaluator(study, fmu) as evaluator:
            return write_outputs(run_dir, store, study, evaluator)


@dataclass(frozen=True)
class RunInfo:
    run_dir: Path
    study: str
    state: str
    generations: int
    evaluations: int
    best: dict[str, float]
    kind: str = "run"  # or "sensitivity", "doe"
    algorithm: str | None = None  # a run's optimiser


def list_runs(folder: str | Path = "runs") -> tuple[list[RunInfo], list[tuple[Path, str]]]:
    """Every readable run under folder (oldest first), and (directory, why) of the unreadable ones."""
    runs, unreadable = [], []
    for db in sorted(Path(folder).glob(f"**/{DATABASE}")):
        try:
            store = RunStore(db.parent)
        except CosimOptError as e:
            unreadable.append((db.parent, str(e)))
            continue
        try:
            meta, history = store.meta(), store.history()
            names = [o["name"] for o in meta.get("study", {}).get("objectives", [])]
            best = dict(zip(names, history[-1].best.tolist())) if history else {}
            kind = meta.get("kind", "run")
            algorithm = meta.get("settings", {}).get("algorithm", "nsga2") if kind == "run" else None
            runs.append(RunInfo(db.parent, meta.get("study", {}).get("name", "?"), store.state(),
                                len(history), store.evaluation_count(), best, kind, algorithm))
        except CosimOptError as e:
            unreadable.append((db.parent, str(e)))
        finally:
            store.close()
    return runs, unreadable
