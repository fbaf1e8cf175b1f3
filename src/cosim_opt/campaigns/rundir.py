"""The lifecycle every campaign (optimisation, sensitivity analysis, DOE) shares: a run
directory is named, made, locked, opened, resumed, written into and listed here only.

One process writes into a run directory at a time: `RunLock` holds an OS file lock on its
`.lock` file, which dies with the process (a SIGKILL leaves no stale lock). Everything that
can be checked (the study against the FMU, the road, the runner) is checked before anything
is written. A run directory that cannot be written (a read-only file system) can still be
listed, reported into another folder and exported.
"""
from __future__ import annotations

import contextlib
import hashlib
import dataclasses
import fcntl
import json
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

from cosim_opt.campaigns.meta import RunMeta
from cosim_opt.campaigns.store import DATABASE, RunStore
from cosim_opt.errors import CosimOptError, StudyError
from cosim_opt.execution import make_runner
from cosim_opt.execution.protocol import Runner
from cosim_opt.execution.robust import robust_runner
from cosim_opt.files import remove_stale_partials, sha256_of
from cosim_opt.fmi.system import component_sha256, is_system
from cosim_opt.outputs import report
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.study import Study
from cosim_opt.problem.study_file import study_from_dict, write_study

LOCK = ".lock"
RUNS = Path("runs")
MAX_WORKERS_PER_CPU = 4
_STARTUP_FILES = {DATABASE, f"{DATABASE}-wal", f"{DATABASE}-shm", "study.toml", LOCK}


def timestamp() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def default_run_dir(*names: str) -> Path:
    """runs/<date>-<time>-<names...>: where a campaign writes unless told (--out)."""
    return RUNS / "-".join([time.strftime("%Y%m%d-%H%M%S"), *names])


def worker_count(study: Study, workers: int | None) -> int:
    """The local workers to start: the option, else the study's, else one per CPU (capped)."""
    n = workers if workers is not None else study.execution.workers
    if n is None:
        return os.cpu_count() or 1
    cap = MAX_WORKERS_PER_CPU * (os.cpu_count() or 1)
    if n > cap:
        raise StudyError([f"{n} workers on a machine with {os.cpu_count()} CPUs: at most {cap} "
                          f"({MAX_WORKERS_PER_CPU} per CPU); more only queue for the CPUs and cost memory"])
    return n


def writable(folder: Path) -> bool:
    return os.access(folder, os.W_OK)


# -- the lock -------------------------------------------------------------------------------
class RunLock:
    """An exclusive OS lock on a run directory, held until release() or the process ends."""

    def __init__(self, run_dir: str | Path, command: str) -> None:
        self.path = Path(run_dir) / LOCK
        try:
            self._fd: int | None = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise CosimOptError(f"cannot lock {run_dir}: {e.strerror}") from None
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self._fd)
            raise CosimOptError(f"{run_dir} is in use by {lock_holder(run_dir) or 'another process'}: "
                                "wait until it ends, or stop it") from None
        me = json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "command": command,
                         "since": timestamp()}).encode()
        os.pwrite(self._fd, me, 0)  # written over the last holder's, then cut: never empty between
        os.ftruncate(self._fd, len(me))

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the lock
            self._fd = None

    def __enter__(self) -> RunLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


HOLDER_WAIT_S = 2.0  # a winner writes who it is just after it locks: a loser waits that long to read it


def lock_holder(run_dir: str | Path) -> str | None:
    """Who holds the run directory's lock ('cosim-opt resume, pid 12 on host'), None if nobody."""
    path = Path(run_dir) / LOCK
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        deadline = time.monotonic() + HOLDER_WAIT_S
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
                return None
            except BlockingIOError:
                pass
            try:
                info = json.loads(os.pread(fd, 4096, 0))
            except ValueError:  # empty or half-written: the holder is writing it
                info = None
            if isinstance(info, dict) or time.monotonic() > deadline:
                break
            time.sleep(0.01)
        info = info if isinstance(info, dict) else {}
        return f"cosim-opt {info.get('command', '?')}, pid {info.get('pid', '?')} on {info.get('host', '?')}"
    finally:
        os.close(fd)


def state_of(run_dir: Path, meta: RunMeta) -> str:
    """running (its directory is locked), interrupted (no process owns it) or finished."""
    if meta.state == "running" and lock_holder(run_dir) is None:
        return "interrupted"
    return meta.state


# -- a new run directory ----------------------------------------------------------------------
def _stillborn(run_dir: Path) -> bool:
    """A run killed while starting: a store with no evaluation and no generation."""
    try:
        store = RunStore(run_dir)
    except CosimOptError:
        return not (run_dir / DATABASE).exists() or (run_dir / DATABASE).stat().st_size == 0
    try:
        return store.evaluation_count() == 0 and store.generation_count() == 0
    except CosimOptError:
        return False
    finally:
        store.close()


def check_run_dir(run_dir: Path) -> None:
    """Refuse an output directory that holds anything but a run killed while starting."""
    try:
        if not run_dir.exists():
            return
        if not run_dir.is_dir():
            raise CosimOptError(f"--out {run_dir} is a file, not a directory: choose another --out")
        names = {p.name for p in run_dir.iterdir()}
        if not names or (names <= _STARTUP_FILES and _stillborn(run_dir)):
            return  # nothing was simulated: it may be started again
        what = "another run" if DATABASE in names else "other files"
        raise CosimOptError(f"output directory {run_dir} exists and holds {what}: choose another --out")
    except OSError as e:
        raise CosimOptError(f"--out {run_dir}: {e.strerror}; choose another --out") from None


def make_dir(folder: Path, option: str = "--out") -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CosimOptError(f"cannot create the directory {folder}: {e.strerror}; choose another {option}") from None


def input_files(study: Study) -> list[Path]:
    """Every file the study's input signals read (CSV roads and signals), of every load case."""
    return sorted({Path(signal.csv_path) for case in study.cases() for signal in case.signals() if signal.csv_path})


def inputs_sha256(files: list[Path]) -> str | None:
    """One hash of the input files: a lone file's own sha256 (what stores of a single CSV road
    recorded), else the hash of every file's path and sha256."""
    if len(files) <= 1:
        return sha256_of(files[0]) if files else None
    return hashlib.sha256("\n".join(f"{f}:{sha256_of(f)}" for f in files).encode()).hexdigest()


@contextlib.contextmanager
def new_run(study: Study, fmu: Path, evaluator: Evaluator, out: str | Path | None, command: str, workers: int,
            dask: str | None, kind: str = "run", **meta: Any) -> Iterator[tuple[Path, RunStore, Study, Runner]]:
    """A fresh run directory, locked by this process, its store holding the resolved study, the
    FMU's and road file's hashes and `meta` (RunMeta fields); with the runner. The directory is
    made only once the runner is up (a scheduler without workers, say, leaves nothing behind)."""
    run_dir = Path(out or default_run_dir(study.name, *([kind] if kind != "run" else []))).absolute()
    check_run_dir(run_dir)
    runner = make_runner(study, fmu, workers=workers, dask=dask or study.execution.dask,
                         timeout_s=study.execution.timeout_s, evaluator=evaluator)
    try:
        make_dir(run_dir)
        with RunLock(run_dir, command):
            check_run_dir(run_dir)  # again, now that no other process can start here
            for name in _STARTUP_FILES - {LOCK}:  # a run killed while starting: start it again
                (run_dir / name).unlink(missing_ok=True)
            resolved = dataclasses.replace(study, fmu=str(fmu))
            store = RunStore(run_dir, create=True)
            try:
                store.set_meta(kind=kind, study=resolved.to_dict(), fmu=str(fmu), fmu_sha256=sha256_of(fmu),
                               components_sha256=component_sha256(fmu) if is_system(fmu) else None,
                               road_sha256=inputs_sha256(input_files(study)),
                               fmu_guid=evaluator.runner.guid,
                               versions=report.package_versions(), started=timestamp(), **meta)
                write_study(resolved, run_dir / "study.toml")
                yield run_dir, store, resolved, robust_runner(runner, study, store.samples)
            finally:
                store.close()
    finally:
        runner.close()


# -- an existing run directory ----------------------------------------------------------------
@dataclass(frozen=True)
class Opened:
    """A run directory opened by a command: its store, what it recorded, and the FMU to use."""

    run_dir: Path
    store: RunStore
    meta: RunMeta
    study: Study
    fmu: Path


@contextlib.contextmanager
def opened_run(run_dir: str | Path, command: str, fmu: str | Path | None = None, *, expected: Study | None = None,
               write: bool = False, out: Path | None = None,
               check: Callable[[RunStore], None] | None = None) -> Iterator[Opened]:
    """An existing run, its study checked against `expected`, its FMU and road file against their
    recorded hashes, `check(store)` between the two. write=True (resume) opens its store for writing, migrating an older one;
    otherwise the store is only read and the lock taken is the one of `out`, where the outputs
    go (by default the run directory itself). Stale partial files there are removed first."""
    run_dir = Path(run_dir).absolute()
    RunStore(run_dir).close()  # is it a run at all, before a lock file is put into it
    target = run_dir if write or out is None else out.absolute()
    if not write and target == run_dir and not writable(run_dir):
        raise CosimOptError(f"{run_dir} cannot be written (a read-only file system?): its outputs cannot be "
                            f"rebuilt in place; pass --out DIR to write them elsewhere")
    make_dir(target)
    with RunLock(target, command):
        remove_stale_partials(target)
        store = RunStore(run_dir, write=write)
        try:
            meta, recorded = _recorded(run_dir, store)
            # as plain data: a study built in Python with lists where the recorded one has tuples is the same study
            if expected is not None and expected.problem().to_dict() != recorded.problem().to_dict():
                changed = "; ".join(differences(recorded.problem().to_dict(), expected.problem().to_dict()))
                raise StudyError([f"the study differs from the one {run_dir} was run with ({changed}; see "
                                  f"{run_dir / 'study.toml'}); resume with that study or start a new run"])
            if check is not None:
                check(store)
            yield Opened(run_dir, store, meta, recorded, _checked_inputs(meta, recorded, fmu))
        finally:
            store.close()


def differences(recorded: Any, given: Any, where: str = "", at_most: int = 5) -> list[str]:
    """What differs between two studies as plain data, a line per key: 'robust.seed: 1 in the run, 2 now'."""
    if isinstance(recorded, dict) and isinstance(given, dict):
        found = []
        for key in [*recorded, *(k for k in given if k not in recorded)]:
            found += differences(recorded.get(key), given.get(key), f"{where}.{key}" if where else str(key))
        return found[:at_most]
    if isinstance(recorded, list) and isinstance(given, list) and len(recorded) == len(given):
        return [d for i, (a, b) in enumerate(zip(recorded, given))
                for d in differences(a, b, f"{where}[{i + 1}]")][:at_most]
    return [] if recorded == given else [f"{where or 'the study'}: {recorded!r} in the run, {given!r} now"]


def _recorded(run_dir: Path, store: RunStore) -> tuple[RunMeta, Study]:
    meta = store.meta()
    if meta.study is None:
        n = store.evaluation_count()
        if n == 0:
            raise CosimOptError(f"{run_dir} was stopped while starting and holds no evaluation: "
                                f"start it again with cosim-opt run --out {run_dir}")
        raise CosimOptError(f"{store.path} is damaged: its study record (meta 'study') is gone, although it "
                            f"holds {n} evaluations; without it the run cannot be resumed or reported. Its "
                            f"evaluations are intact (sqlite3 {store.path} \"SELECT x, f FROM evaluations\"), "
                            f"and {run_dir / 'study.toml'} holds the study it ran, to start it again from")
    return meta, study_from_dict(meta.study, source=str(run_dir / DATABASE))


def _checked_inputs(meta: RunMeta, study: Study, fmu: str | Path | None) -> Path:
    """The run's FMU (or `fmu`, if it has the recorded hash), a system's components and its road
    file unchanged."""
    if fmu is None and meta.fmu is None:
        raise CosimOptError("the store does not name its FMU: pass --fmu with the run's FMU")
    path = Path(fmu or meta.fmu or "").absolute()
    # resume and report take a moved system through --fmu too (they have no --system)
    what, given = ("system", "{} .ssp or .ssd (--fmu takes the run's system too)") if is_system(path) \
        else ("FMU", "{} FMU")
    if not path.is_file():
        raise CosimOptError(f"the run's {what} {path} is gone: pass --fmu with {given.format('the same')}")
    sha = sha256_of(path)
    if sha != meta.fmu_sha256:
        raise CosimOptError(f"{path} is not the {what} this run used (sha256 {sha[:12]}... != recorded "
                            f"{(meta.fmu_sha256 or '?')[:12]}...): pass --fmu with {given.format('the original')}")
    if meta.components_sha256 is not None:  # an .ssd's FMUs lie beside it, outside its own hash
        now = component_sha256(path)
        for name, recorded in meta.components_sha256.items():
            if now.get(name) != recorded:
                raise CosimOptError(f"the FMU of component {name} of {path.name} is not the one this run used "
                                    f"(sha256 {(now.get(name) or 'none')[:12]}... != recorded {recorded[:12]}...): "
                                    "restore the component's FMU, or start a new run")
    files = input_files(study)
    for file in files:
        if not file.is_file():
            raise CosimOptError(f"the run's input file {file} is gone; put it back to continue")
    if files and meta.road_sha256 and inputs_sha256(files) != meta.road_sha256:
        raise CosimOptError(f"the input file{'s' if len(files) > 1 else ''} {', '.join(map(str, files))} changed "
                            "since the run started (the sha256 differs from the recorded one): restore "
                            f"{'them' if len(files) > 1 else 'it'}, or start a new run")
    return path


def recorded(run_dir: str | Path) -> tuple[RunMeta, Study]:
    """What a run recorded and the study it was started with, read from its store."""
    run_dir = Path(run_dir).absolute()
    store = RunStore(run_dir)
    try:
        return _recorded(run_dir, store)
    finally:
        store.close()


def recorded_study(run_dir: str | Path) -> Study:
    """The study a run was started with, from its store."""
    return recorded(run_dir)[1]


# -- listing -----------------------------------------------------------------------------------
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


def list_runs(folder: str | Path = RUNS) -> tuple[list[RunInfo], list[tuple[Path, str]]]:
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
            study = meta.study or {}
            names = [o.get("name", "?") for o in study.get("objectives", []) if isinstance(o, dict)]
            best = dict(zip(names, history[-1].best.tolist())) if history else {}
            algorithm = (meta.settings.algorithm if meta.settings else "nsga2") if meta.kind == "run" else None
            runs.append(RunInfo(db.parent, str(study.get("name", "?")), state_of(db.parent, meta), len(history),
                                store.evaluation_count(), best, meta.kind, algorithm))
        except CosimOptError as e:
            unreadable.append((db.parent, str(e)))
        finally:
            store.close()
    return runs, unreadable


def runs_table(folder: str | Path = RUNS) -> list[str]:
    """`cosim-opt runs`: a line per run under folder (state, generation, evaluations, best
    objectives), then one per unreadable run directory and why."""
    found, unreadable = list_runs(folder)
    if not found and not unreadable:
        return [f"no runs under {folder}/"]
    lines = [f"{'run directory':<48} {'study':<12} {'kind':<11} {'algorithm':<10} {'state':<12} {'gen':>5} "
             f"{'evals':>7}  best"] if found else []
    for r in found:
        best = " ".join(f"{k} {v:.4g}" for k, v in r.best.items())
        generations = str(r.generations) if r.kind == "run" else "-"
        lines.append(f"{str(r.run_dir):<48} {r.study:<12} {r.kind:<11} {r.algorithm or '-':<10} {r.state:<12} "
                     f"{generations:>5} {r.evaluations:>7}  {best}")
    return lines + [f"unreadable: {run_dir}: {why}" for run_dir, why in unreadable]
