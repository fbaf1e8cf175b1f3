"""Runs: start one, resume one, rebuild its outputs from the store, list them."""
from __future__ import annotations

import dataclasses
import importlib
import os
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

from . import report
from .errors import CosimOptError, StudyError
from .evaluate import Evaluator
from .optimize import Result, Settings, final_population, optimise
from .runners import make_runner
from .store import DATABASE, RunStore
from .study import Study, study_from_dict, write_study


@dataclass(frozen=True)
class RunOutcome:
    run_dir: Path
    result: Result
    summary: str  # the Table-2 markdown
    failures: list[tuple[str, str, int]]


def new_run_dir(out: str | Path | None, study: Study) -> Path:
    """A fresh run directory; refuses one that holds anything."""
    run_dir = Path(out or f"runs/{time.strftime('%Y%m%d-%H%M%S')}-{study.name}")
    if run_dir.exists() and (not run_dir.is_dir() or any(run_dir.iterdir())):
        what = "another run" if (run_dir / DATABASE).exists() else "other files"
        raise CosimOptError(f"output directory {run_dir} exists and holds {what}: choose another --out")
    return run_dir


def _workers(study: Study, workers: int | None) -> int:
    if workers is not None:
        return workers
    return study.execution.workers if study.execution.workers is not None else (os.cpu_count() or 1)


def start(study: Study, fmu: str | Path, settings: Settings, out: str | Path | None = None, *,
          workers: int | None = None, dask: str | None = None,
          on_start: Callable | None = None, on_generation: Callable | None = None) -> RunOutcome:
    """A new run: check the study against the FMU, then create the run directory and go."""
    with Evaluator(study, fmu) as evaluator:  # every problem of the study, before anything is written
        guid = evaluator.runner.model_description.guid
    run_dir = new_run_dir(out, study)
    run_dir.mkdir(parents=True, exist_ok=True)
    resolved = dataclasses.replace(study, fmu=str(Path(fmu).resolve()))
    write_study(resolved, run_dir / "study.toml")
    store = RunStore(run_dir, create=True)
    try:
        store.set_meta(study=resolved.to_dict(), fmu=str(Path(fmu).resolve()), fmu_sha256=report.sha256_of(fmu),
                       fmu_guid=guid, seed=settings.seed, settings=asdict(settings),
                       versions=report.package_versions(), started=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
        return _execute(run_dir, store, resolved, fmu, settings, workers, dask, on_start, on_generation)
    finally:
        store.close()


def resume(run_dir: str | Path, *, fmu: str | Path | None = None, study: Study | None = None,
           workers: int | None = None, dask: str | None = None,
           on_start: Callable | None = None, on_generation: Callable | None = None) -> RunOutcome:
    """Continue a run from its store; refuses another FMU or another study."""
    run_dir = Path(run_dir)
    store = RunStore(run_dir)
    try:
        meta = store.meta()
        state = store.state()
        if state == "running":
            raise CosimOptError(f"{run_dir} is being run by process {meta.get('pid')} on {meta.get('host')}")
        recorded = study_from_dict(meta["study"], source=str(run_dir / DATABASE))
        if study is not None and study.problem() != recorded.problem():
            raise StudyError([f"the study differs from the one {run_dir} was run with "
                              f"(see {run_dir / 'study.toml'}); resume with that study or start a new run"])
        fmu = Path(fmu or meta["fmu"])
        if not fmu.is_file():
            raise CosimOptError(f"the run's FMU {fmu} is gone: pass --fmu with the same file")
        sha = report.sha256_of(fmu)
        if sha != meta["fmu_sha256"]:
            raise CosimOptError(f"{fmu} is not the FMU this run used (sha256 {sha[:12]}... != recorded "
                                f"{meta['fmu_sha256'][:12]}...): resume with the original FMU")
        settings = Settings(**meta["settings"])
        if state == "finished":  # nothing to simulate: just derive the outputs again
            history = store.history()
            X, F, front = final_population(store)
            result = Result(X, F, front, history, bool(meta.get("converged")), 0.0, 0.0, 0)
            summary = write_outputs(run_dir, store, recorded, fmu, result)
            return RunOutcome(run_dir, result, summary, store.failures())
        return _execute(run_dir, store, recorded, fmu, settings, workers, dask, on_start, on_generation)
    finally:
        store.close()


def _execute(run_dir, store, study, fmu, settings, workers, dask, on_start, on_generation) -> RunOutcome:
    # matplotlib takes a second to import: do it while the main process waits for simulations
    threading.Thread(target=importlib.import_module, args=("cosim_opt.plots",), daemon=True).start()
    store.mark_running()
    runner = make_runner(study, fmu, workers=_workers(study, workers), dask=dask or study.execution.dask,
                         timeout_s=study.execution.timeout_s)
    try:
        if on_start is not None:
            on_start(run_dir, runner)
        result = optimise(study, runner, settings, store, on_generation=on_generation)
    except BaseException:
        try:
            store.set_meta(state="interrupted")
        except CosimOptError:
            pass  # the store cannot be written (a full disk): the original error says so
        raise
    finally:
        runner.close()
    store.set_meta(state="finished", converged=result.converged, finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    summary = write_outputs(run_dir, store, study, fmu, result)
    return RunOutcome(run_dir, result, summary, store.failures())


def write_outputs(run_dir: Path, store: RunStore, study: Study, fmu: str | Path,
                  result: Result | None = None) -> str:
    """pareto.csv, the summary, history, figures and provenance, all from the store."""
    t0 = time.perf_counter()
    X, F, front_index = final_population(store)
    if len(front_index) == 0:
        raise CosimOptError("no design of the final population simulated successfully; "
                            f"see the failures in {run_dir / DATABASE}")
    front = report.Front.of(X[front_index], F[front_index])
    with Evaluator(study, fmu) as evaluator:
        reference_x = evaluator.reference_design
        reference_f = evaluator.objectives(reference_x)
        responses = {"times": evaluator.grid.output_times,
                     "trade_off": evaluator.response(front.X[front.picks.trade_off]).outputs,
                     "reference": evaluator.response(reference_x).outputs}
        units, descriptions = evaluator.describe(evaluator.objective_outputs)
    history = store.history()
    report.write_pareto_csv(run_dir / "pareto.csv", study, front)
    summary = report.write_summary(run_dir, study, report.summary_rows(study, front, reference_x, reference_f))
    report.write_history(run_dir / "history.csv", study, history)
    figures = report.write_figures(run_dir, study, front, history, responses, units, descriptions)
    meta = store.meta()
    extra = {}
    if result is not None:
        extra = {"seconds_this_session": round(result.seconds, 2),
                 "seconds_evaluating": round(result.evaluation_seconds, 2),
                 "simulated_this_session": result.simulated}
    failures = store.failures()
    provenance = {
        **{k: meta.get(k) for k in ("fmu", "fmu_sha256", "fmu_guid", "seed", "settings", "versions",
                                    "started", "finished", "state", "converged")},
        "study": study.name, "generations": len(history), "evaluations": store.evaluation_count(),
        "seconds": round(history[-1].seconds, 2) if history else 0.0,
        "failed": sum(n for _, _, n in failures), "front_size": len(front_index), "population": len(X), **extra}
    report.write_html(run_dir, study, summary, provenance, failures, figures)
    provenance["seconds_reporting"] = round(time.perf_counter() - t0, 2)
    report.write_json(run_dir / "provenance.json", provenance)
    return summary


def recorded_study(run_dir: str | Path) -> Study:
    """The study a run was started with, from its store."""
    store = RunStore(run_dir)
    try:
        return study_from_dict(store.meta()["study"], source=str(Path(run_dir) / DATABASE))
    finally:
        store.close()


def rebuild(run_dir: str | Path, fmu: str | Path | None = None) -> str:
    """`cosim-opt report`: derive every output again from the store."""
    run_dir = Path(run_dir)
    store = RunStore(run_dir)
    try:
        meta = store.meta()
        study = study_from_dict(meta["study"], source=str(run_dir / DATABASE))
        return write_outputs(run_dir, store, study, fmu or meta["fmu"])
    finally:
        store.close()


@dataclass(frozen=True)
class RunInfo:
    run_dir: Path
    study: str
    state: str
    generations: int
    evaluations: int
    best: dict[str, float]


def list_runs(folder: str | Path = "runs") -> list[RunInfo]:
    """Every run directory under folder, oldest first."""
    out = []
    for db in sorted(Path(folder).glob(f"**/{DATABASE}")):
        try:
            store = RunStore(db.parent)
        except CosimOptError:
            continue
        try:
            meta, history = store.meta(), store.history()
            names = [o["name"] for o in meta.get("study", {}).get("objectives", [])]
            best = dict(zip(names, history[-1].best.tolist())) if history else {}
            out.append(RunInfo(db.parent, meta.get("study", {}).get("name", "?"), store.state(),
                               len(history), store.evaluation_count(), best))
        finally:
            store.close()
    return out
