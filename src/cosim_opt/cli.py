"""Command line: `cosim-opt run|resume|report|runs|simulate|sensitivity|doe|export|inspect`.
A thin shell over the library (docs/cli.md: every option of every command).

Errors of the user's making (a study that does not fit, a missing file) print one
message and exit 2 (study) or 1 (anything else); never a traceback.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from cosim_opt import __version__
from cosim_opt.errors import CosimOptError, StudyError
from cosim_opt.files import stdout_to_stderr
from cosim_opt.execution.termination import Terminated, handle_signals, raise_if_interrupted
from cosim_opt.fmi.model import fmu_summary, variable_lines
from cosim_opt.fmi.system import is_system, read_system
from cosim_opt.fmi.system_checks import summary_lines
from cosim_opt.fmi.loop_info import FMU_LOGGING
from cosim_opt.fmi.runner import check_runnable, describe_fmu, read_variables
from cosim_opt.problem.checks import float64_problem
from cosim_opt.problem.signal_checks import signal_warnings
from cosim_opt.problem.fmu_checks import unfed_inputs_note
from cosim_opt.problem.parameter_sets import read_parameter_set
from cosim_opt.problem.skeleton import study_skeleton
from cosim_opt.optimisers.algorithms import ALGORITHMS
from cosim_opt.optimisers.settings import Settings
from cosim_opt.outputs.progress import Progress, analysis_progress, duration
from cosim_opt.problem.study import Study, paper_study
from cosim_opt.problem.study_file import load_study

if TYPE_CHECKING:  # the campaigns are imported when a command needs them (a fast --help)
    from cosim_opt.campaigns.optimisation import RunOutcome
    from cosim_opt.campaigns.sensitivity import Outcome


def _study(args: argparse.Namespace) -> Study:
    return load_study(args.study) if args.study else paper_study()


def _fmu_path(args: argparse.Namespace, study: Study) -> str:
    """The study's FMU; says once, before a command runs, what no signal feeds or a signal loses."""
    path = args.fmu or study.fmu
    if path is None:
        raise StudyError(["no FMU given: pass --fmu (or --system) or set 'fmu' (or 'system') in the study file"])
    for note in unfed_inputs_note(study, path) + signal_warnings(study):
        print(note, file=sys.stderr)
    return path


def parse_assignments(items: list[str]) -> dict[str, float]:
    """'name=value' strings -> {name: value}; every malformed item reported at once."""
    values, problems = {}, []
    for item in items:
        name, sep, text = item.partition("=")
        try:
            if not sep or not name.strip():
                raise ValueError
            values[name.strip()] = float(text)
        except ValueError:
            problems.append(f"--set {item!r}: expected NAME=NUMBER, e.g. --set kf1=12000")
            continue
        written = text.strip().lstrip("+-")
        if written.isdigit() and (inexact := float64_problem(int(text))):  # digits: an integer as written
            problems.append(f"--set {item!r}: {inexact}")
    if problems:
        raise StudyError(problems)
    return values


def _settings(args: argparse.Namespace, study: Study) -> Settings:
    extra = {"max_generations": args.max_generations} if args.max_generations else {}
    return Settings(pop_size=args.pop_size, generations=args.generations, seed=args.seed,
                    algorithm=args.algorithm or study.optimiser.algorithm,
                    max_evaluations=args.max_evaluations or study.optimiser.max_evaluations,
                    batch_size=args.batch_size, confidence=args.confidence, **extra)


def _report_outcome(outcome: "RunOutcome", study_name: str) -> int:
    r = outcome.result
    print(f"\n{study_name}: {len(r.front)} non-dominated designs after {len(r.history)} generations "
          f"({'converged' if r.converged else 'limit reached'}); {r.history[-1].evaluations} designs, "
          f"{r.simulated} simulated in this session, {duration(r.seconds)}")
    if outcome.failures:
        from cosim_opt.campaigns.store import failure_lines
        total = sum(n for _, _, n in outcome.failures)
        print(f"{total} designs failed (infeasible for the optimiser):")
        print(failure_lines(outcome.failures))
    print(outcome.summary)
    print(f"\nrun directory: {outcome.run_dir}/")
    return 0


def _run(args: argparse.Namespace) -> int:
    from cosim_opt.campaigns import optimisation
    study = _study(args)
    fmu = _fmu_path(args, study)
    settings = _settings(args, study)
    progress = Progress(study)
    outcome = optimisation.start(study, fmu, settings, args.out, workers=args.workers, dask=args.dask,
                         on_start=progress.attach, on_generation=progress)
    return _report_outcome(outcome, study.name)


def _analysis_outcome(outcome: "Outcome") -> int:
    if outcome.failed:
        print(f"warning: {outcome.failed} samples failed; {outcome.left_out} samples were left out of the "
              f"analysis (each failed sample takes its block with it)" if outcome.kind == "sensitivity" else
              f"warning: {outcome.failed} designs failed; doe.csv says why", file=sys.stderr)
    print(outcome.table)
    print(f"\n{outcome.simulated} simulated in this session; outputs in {outcome.run_dir}/")
    return 0


def _analyse(args: argparse.Namespace) -> int:
    from cosim_opt.campaigns import sensitivity
    from cosim_opt.campaigns.meta import Plan
    study = _study(args)
    fmu = _fmu_path(args, study)
    plan = Plan(args.command, args.method, args.samples, args.seed)
    outcome = sensitivity.start(args.command, study, fmu, plan, args.out, workers=args.workers, dask=args.dask,
                                on_progress=analysis_progress(f"{args.command} {args.method}"))
    return _analysis_outcome(outcome)


def _resume(args: argparse.Namespace) -> int:
    from cosim_opt.campaigns import optimisation, rundir, sensitivity
    if sensitivity.is_analysis(args.run_dir):
        return _analysis_outcome(sensitivity.resume(args.run_dir, fmu=args.fmu, workers=args.workers,
                                                    dask=args.dask, on_progress=analysis_progress("resume")))
    study = load_study(args.study) if args.study else None
    recorded = rundir.recorded_study(args.run_dir)
    progress = Progress(recorded)
    outcome = optimisation.resume(args.run_dir, fmu=args.fmu, study=study, workers=args.workers, dask=args.dask,
                          on_start=progress.attach, on_generation=progress)
    return _report_outcome(outcome, recorded.name)


def _report(args: argparse.Namespace) -> int:
    from cosim_opt.campaigns import optimisation, sensitivity
    if sensitivity.is_analysis(args.run_dir):
        print(sensitivity.rebuild(args.run_dir, fmu=args.fmu, out=args.out).table)
    else:
        print(optimisation.rebuild(args.run_dir, args.fmu, out=args.out))
    print(f"\noutputs rebuilt in {args.out or args.run_dir}/")
    return 0


def _runs(args: argparse.Namespace) -> int:
    from cosim_opt.campaigns import rundir
    print("\n".join(rundir.runs_table(args.folder)))
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from cosim_opt.campaigns import simulation
    try:
        with stdout_to_stderr() if args.json else contextlib.nullcontext():  # stdout: the JSON alone
            study = _study(args)
            fmu = _fmu_path(args, study)
            parameter_sets = [read_parameter_set(path) for path in args.parameters or []]
            outcome = simulation.simulate(study, fmu, parameter_sets=parameter_sets,
                                          assignments=parse_assignments(args.set or []), out=args.out)
    except simulation.DesignFailed as e:
        if args.json:  # what a script reads: every value null, and why
            print(json.dumps(e.as_json(), allow_nan=False))
        raise
    if args.json:
        print(json.dumps(outcome.as_json(), allow_nan=False))  # an ok evaluation is finite: never Infinity or NaN
    else:
        print(f"Objectives of the design ({outcome.label}):")
        for o in study.objectives:
            print(f"  {o.name} = {outcome.objectives[o.name]:.6g} {o.unit}{outcome.spread(o.name)}")
        for c in study.constraints:
            v = outcome.constraints[c.name]
            limits = " and ".join(f"{w} {lim:g}" for w, lim in (("<=", c.upper), (">=", c.lower)) if lim is not None)
            unit = "" if c.statistic == "probability" else f" {c.unit}"
            print(f"  constraint {c.name} = {v:.6g}{unit}{outcome.spread(c.name)} (must be {limits}: "
                  f"{'met' if outcome.violations[c.name] <= 0 else 'VIOLATED'})")
    figures = {0: "", 1: " and figure"}.get(len(outcome.figures), " and figures")  # what was written, no more
    print(f"time series{figures} in {outcome.out}/", file=sys.stderr if args.json else sys.stdout)
    return 0


def _export(args: argparse.Namespace) -> int:
    from cosim_opt.campaigns import rundir, sensitivity
    from cosim_opt.outputs import export, system_export
    run_dir, out = Path(args.run_dir), Path(args.out)
    meta, study = rundir.recorded(run_dir)
    if sensitivity.is_analysis(run_dir):
        raise CosimOptError(f"{run_dir} holds a sensitivity analysis or a DOE, which has no Pareto front: export "
                            "takes a design of an optimisation run (cosim-opt run), a pick letter or a row of "
                            "its pareto.csv")
    system_export.check_kind(out, meta.fmu)
    label, design = export.chosen_design(run_dir, study, args.design)
    values = export.parameter_values(study, design)
    if out.suffix.lower() == ".ssp":
        ssv = system_export.write_system(out, meta.fmu, meta.fmu_sha256, study.name, label, values)
        print(f"design {label} of {run_dir}: the system with {len(values)} parameters bound ({ssv}) written to {out}")
        return 0
    export.write_design(out, f"{study.name} {label}", values, Path(study.fmu or "model.fmu").name)
    print(f"design {label} of {run_dir}: {len(values)} parameters written to {args.out}")
    return 0


def _inspect(args: argparse.Namespace) -> int:
    if args.skeleton:
        if args.system:
            raise CosimOptError("inspect --skeleton takes an FMU (--fmu); for a system, name its variables "
                                "component.variable, as `inspect --system` lists them")
        md = describe_fmu(args.fmu)
        print(study_skeleton(str(Path(args.fmu).absolute()), md, read_variables(md)), end="")
        return 0
    if args.system:
        system = read_system(args.system)
        try:
            lines, variables = summary_lines(system), system.variables
        finally:
            system.close()
    else:
        md = describe_fmu(args.fmu)
        variables = read_variables(md)
        lines = [fmu_summary(args.fmu, md),
                 *(f"  warning: {problem}" for problem in check_runnable(args.fmu, md))]
    print("\n".join(lines + variable_lines(variables)))
    return 0


def _int_at_least(low: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value: int | None = int(text)
        except ValueError:  # 1e3, 2.5, abc
            value = None
        if value is None or value < low:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {text}")
        return value
    return parse


_positive_int, _non_negative_int = _int_at_least(1), _int_at_least(0)


def _study_options(parser: argparse.ArgumentParser) -> None:
    model = parser.add_mutually_exclusive_group()
    model.add_argument("--fmu", help="the vehicle FMU (default: the study's 'fmu')")
    model.add_argument("--system", help="a system of FMUs in its place: an SSP archive (.ssp) or an .ssd beside its "
                                        "FMUs; the study names variables component.variable")
    parser.add_argument("--study", help="a TOML study file (default: the paper's study)")


def _runner_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--workers", type=_non_negative_int, default=None,
                        help="local worker processes (default: the study's execution.workers, else one "
                             "per CPU; 0 evaluates in the main process, without the per-design timeout)")
    parser.add_argument("--dask", metavar="ADDRESS", default=None,
                        help="evaluate on this Dask scheduler's cluster, e.g. tcp://host:8786")
    parser.add_argument("--fmu-logging", action="store_true", help="FMU debug logging on: a failed design's whole log")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cosim-opt", description="Design optimisation through FMI co-simulation.")
    parser.add_argument("--version", action="version", version=f"cosim-opt {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="optimise a study (default: the paper's, with NSGA-II)")
    _study_options(run)
    run.add_argument("--algorithm", choices=list(ALGORITHMS), default=None,
                     help="; ".join(f"{name}: {info.summary}" for name, info in ALGORITHMS.items()) +
                     " (default: the study's [optimiser] algorithm, else nsga2)")
    run.add_argument("--max-evaluations", type=_positive_int, default=None,
                     help="evaluate at most this many designs (next to the convergence rule)")
    run.add_argument("--batch-size", type=_positive_int, default=None,
                     help="surrogate, nsga2-async: designs per round on a runner that does not stream (--workers 0, "
                          "--dask); the surrogate's per generation record (default: twice the workers, at least 4)")
    run.add_argument("--confidence", type=float, default=0.0, metavar="K",
                     help="surrogate: minimise the models' lower bound mean - K std instead of their mean "
                          "(default 0; try 1-2 for a rough or noisy FMU)")
    run.add_argument("--generations", type=_positive_int, default=None,
                     help="run exactly this many generations (default: until the best hypervolume "
                          "improves < 0.1%% over 20 generations, at most --max-generations)")
    run.add_argument("--max-generations", type=_positive_int, default=None, help="cap of the default (400)")
    run.add_argument("--pop-size", type=_positive_int, default=120)
    run.add_argument("--seed", type=_non_negative_int, default=1)
    run.add_argument("--out", help="run directory (default: runs/<timestamp>-<study>)")
    _runner_options(run)
    run.set_defaults(func=_run)

    resume = sub.add_parser("resume", help="continue a run that was interrupted, and finish it")
    resume.add_argument("run_dir")
    resume.add_argument("--fmu", help="the run's FMU, if it moved (it must be the same file)")
    resume.add_argument("--study", help="check that this study is the one the run used")
    _runner_options(resume)
    resume.set_defaults(func=_resume)

    rep = sub.add_parser("report", help="rebuild a run's pareto.csv, summary and figures from its store")
    rep.add_argument("run_dir")
    rep.add_argument("--fmu", help="the run's FMU, if it moved")
    rep.add_argument("--out", help="write the outputs into this directory instead of the run directory "
                                   "(e.g. for a run on a read-only file system)")
    rep.set_defaults(func=_report)

    listing = sub.add_parser("runs", help="list runs with their state, generation and best objectives")
    listing.add_argument("folder", nargs="?", default="runs")
    listing.set_defaults(func=_runs)

    simulate = sub.add_parser("simulate", help="simulate one design and print its objectives")
    _study_options(simulate)
    simulate.add_argument("--set", action="append", metavar="NAME=VALUE",
                          help="set a parameter or a state's start value (initial=\"exact\"): what "
                               "[fixed_parameters] may set, checked as they are (its type's range, declared min and "
                               "max, enumeration items); repeatable; the rest stay at the FMU's start values")
    simulate.add_argument("--parameters", action="append", metavar="FILE.ssv",
                          help="apply an SSP parameter set (repeatable, before --set), e.g. from cosim-opt export")
    simulate.add_argument("--json", action="store_true",
                          help="print one JSON object: objective -> value, constraints, feasible, load_cases, a robust "
                               "study's standard_errors and samples (alone on stdout: what the FMU or a function "
                               "objective prints goes to stderr)")
    simulate.add_argument("--out", help="directory for timeseries.csv, responses.png and a robust study's samples.csv "
                                        "(default: runs/<timestamp>-simulate)")
    simulate.add_argument("--fmu-logging", action="store_true", help="FMU debug logging on: a failed design's whole log")
    simulate.set_defaults(func=_simulate)

    for name, methods, text in (
            ("sensitivity", ("sobol", "morris"), "global sensitivity analysis of every objective and constraint (SALib)"),
            ("doe", ("lhs", "sobol", "factorial"), "a design of experiments: sampled designs with their values")):
        analysis = sub.add_parser(name, help=text)
        _study_options(analysis)
        analysis.add_argument("--method", choices=methods, required=True)
        analysis.add_argument("--samples", type=_positive_int, required=True,
                              help="sobol: base samples N (a power of 2; N (D + 2) simulations); morris: "
                                   "trajectories (N (D + 1) simulations); doe: designs (factorial: levels^D <= N)")
        analysis.add_argument("--seed", type=_non_negative_int, default=1)
        analysis.add_argument("--out", help=f"output directory (default: runs/<timestamp>-<study>-{name})")
        _runner_options(analysis)
        analysis.set_defaults(func=_analyse)

    export = sub.add_parser("export", help="write a chosen design as an SSP parameter set (.ssv), TOML, or, for a "
                                           "system run, the system (.ssp) with the design bound")
    export.add_argument("run_dir")
    export.add_argument("--design", required=True, help="a pick letter (A, ..., E) or a pareto.csv row number")
    export.add_argument("--out", required=True, help="e.ssv (SSP 1.0 ParameterSet), e.toml ([fixed_parameters]), "
                                                     "e.csv (for fmucontainer: an FMU with the design as start values) "
                                                     "or, for a system run, e.ssp (the run's system, its SSD binding "
                                                     "the design from resources/<study>_<label>.ssv)")
    export.set_defaults(func=_export)

    inspect = sub.add_parser("inspect", help="list an FMU's parameters, inputs and outputs")
    model = inspect.add_mutually_exclusive_group(required=True)
    model.add_argument("--fmu")
    model.add_argument("--system", help="an SSP system (.ssp, .ssd): its components, connections and variables")
    inspect.add_argument("--skeleton", action="store_true", help="print a study file for this FMU")
    inspect.set_defaults(func=_inspect)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "system", None):
        if not is_system(args.system):
            parser.error(f"--system {args.system}: a system is an .ssp archive or an .ssd file; give an FMU with --fmu")
        args.fmu = args.system
    handle_signals()
    if getattr(args, "fmu_logging", False):
        os.environ[FMU_LOGGING] = "1"  # for this process and the workers, which inherit it
    try:
        try:
            code: int = args.func(args)
            return code
        except (CosimOptError, OSError):
            raise_if_interrupted()  # an FMU's failure that the signal caused (it landed in the FMU's code)
            raise
    except StudyError as e:
        print("cosim-opt: the study cannot run:\n  " + "\n  ".join(e.problems), file=sys.stderr)
        return 2
    except CosimOptError as e:
        print(f"cosim-opt: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:  # Ctrl-C, or SIGTERM (Terminated): the run is left resumable
        said = [str(e) or "interrupted", *getattr(e, "__notes__", ())]  # a run's note: how it goes on
        print(f"cosim-opt: {'; '.join(said)}", file=sys.stderr)
        return 143 if isinstance(e, Terminated) else 130
    except BrokenPipeError:  # the reader went away (`cosim-opt runs | head`): nothing left to say
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except OSError as e:  # the environment: a full disk, a file-size limit, a permission
        where = f" ({e.filename})" if e.filename else ""
        print(f"cosim-opt: error: {e.strerror or e}{where}; what was stored is kept", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
