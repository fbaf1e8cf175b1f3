"""Hard edges of what cosim-opt says (issue 29): an FMU it cannot run named for what it offers, the
first line of a run saying what the FMU is fed, an interrupted run saying how it goes on, the
paper's Table-2 only beside the paper's question; and the model-exchange path held to FMPy's own
cost: a constant input set once, the grid's memory check counting FMPy's record."""
from __future__ import annotations

import dataclasses
import io
import os
import shlex
import signal
import sys
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cosim_opt import cli
from cosim_opt.errors import FmuError, SimulationError, StudyError
from cosim_opt.execution import termination
from cosim_opt.execution.termination import Terminated
from cosim_opt.fmi.model import Grid
from cosim_opt.fmi.model_exchange import RELATIVE_TOLERANCE, SOLVER, simulate_model_exchange
from cosim_opt.fmi.runner import FmuRunner
from cosim_opt.outputs import report
from cosim_opt.problem import checks
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.study import DesignVariable, paper_study
from cosim_opt.problem.study_file import load_study, study_from_dict
from native_fmus import build_native_fmu, oscillator_xml

ROOT = Path(__file__).resolve().parents[1]
FMUS = ROOT / "tests" / "fmus"

# Reference-FMUs' Clocks.fmu, as far as its interfaces go: an FMI 3 model description with only
# <ScheduledExecution>
CLOCKS_XML = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Clocks" instantiationToken="{clocks-test}"
    generationTool="Reference FMUs (test copy)">
  <ScheduledExecution modelIdentifier="Clocks"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Clock name="inClock1" valueReference="1001" causality="input" intervalVariability="countdown"/>
    <Int32 name="inClock1Ticks" valueReference="2001" causality="output" variability="discrete" clocks="1001"/>
  </ModelVariables>
  <ModelStructure><Output valueReference="2001"/></ModelStructure>
</fmiModelDescription>
"""


@pytest.fixture
def clocks_fmu(tmp_path: Path) -> Path:
    path = tmp_path / "Clocks.fmu"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("modelDescription.xml", CLOCKS_XML)
        archive.writestr("binaries/x86_64-linux/Clocks.so", b"")  # never loaded: refused before
    return path


# -- an FMU of scheduled execution only --------------------------------------------------------

def test_inspect_says_once_that_a_scheduled_execution_fmu_is_not_run(clocks_fmu, capsys):
    assert cli.main(["inspect", "--fmu", str(clocks_fmu)]) == 0
    out = capsys.readouterr().out
    assert "offers only scheduled execution (FMI 3), which cosim-opt does not run" in out
    assert out.count("scheduled execution") == 1
    assert "model exchange only" not in out and "neither" not in out
    assert "inClock1Ticks" in out  # its variables are still listed


def test_running_a_scheduled_execution_fmu_is_refused_for_what_it_offers(clocks_fmu):
    with pytest.raises(FmuError, match="offers only scheduled execution") as refused:
        FmuRunner(clocks_fmu)
    assert "neither" not in str(refused.value)


# -- the first line of a run: what the FMU is fed -----------------------------------------------

class RunnerLike:
    """What Progress.attach reads of a runner; loop_info as halfcar.fmu's runner reports it (FMI
    2.0, no input interpolation: its road comes through extra inputs)."""

    name = "serial"
    live_workers = 1
    loop_info = {"loop": "compiled", "reason": None, "fmi_version": "2.0", "input_derivatives": 0,
                 "fmu_logging": False}


def first_line(study: Any) -> str:
    stream = io.StringIO()
    cli.Progress(study, stream).attach(Path("runs/x"), RunnerLike())  # type: ignore[arg-type]
    return stream.getvalue()


def test_a_paper_run_says_the_road_arrives_through_its_slope_and_curvature_inputs():
    line = first_line(paper_study())
    assert "held" not in line  # nothing is held: the FMU drives over a quadratic across each step
    assert "z01, z02 as quadratics across each step through their slope and curvature inputs " \
           "dz01, ddz01, dz02, ddz02" in line


def test_an_input_without_rate_inputs_is_said_to_be_held_and_named():
    study = dataclasses.replace(paper_study(), road=dataclasses.replace(
        paper_study().road, front_rate_input=None, rear_rate_input=None, front_curvature_input=None,
        rear_curvature_input=None))
    assert "z01, z02 held across each step" in first_line(study)


# -- an interrupted run says how it goes on ------------------------------------------------------

@pytest.fixture
def signals_restored(monkeypatch):
    """cli.main installs the run's signal handlers: put the test process's back afterwards."""
    monkeypatch.setattr(termination._State, "pending", None)
    monkeypatch.setattr(sys, "unraisablehook", sys.unraisablehook)
    previous = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    yield
    signal.signal(signal.SIGTERM, previous[0])
    signal.signal(signal.SIGINT, previous[1])
    termination._State.pending = None


def test_an_interrupt_in_a_resumable_block_carries_the_command_that_goes_on(tmp_path):
    run_dir = tmp_path / "a run"
    with pytest.raises(KeyboardInterrupt) as interrupted:
        with termination.resumable(run_dir):
            raise KeyboardInterrupt
    assert interrupted.value.__notes__ == [f"the run can go on: cosim-opt resume {shlex.quote(str(run_dir))}"]


@pytest.mark.usefixtures("signals_restored")
def test_an_fmu_failure_a_sigterm_caused_in_a_run_becomes_the_resumable_interrupt(tmp_path):
    termination.handle_signals()
    with pytest.raises(Terminated) as interrupted:
        with termination.resumable(tmp_path):
            try:
                os.kill(os.getpid(), signal.SIGTERM)
                for _ in range(1000):  # the handler runs here, between bytecodes
                    pass
            except KeyboardInterrupt:
                pass  # what PythonFMU's C layer does with it
            raise SimulationError("simulation of car.fmu failed: fmi2DoStep returned fmi2Fatal")
    assert f"cosim-opt resume {tmp_path}" in interrupted.value.__notes__[0]


def interrupt_at_first_generation(*args: object) -> None:
    raise KeyboardInterrupt  # Ctrl-C, landing in the run's main loop


def sigterm_at_first_generation(*args: object) -> None:
    os.kill(os.getpid(), signal.SIGTERM)
    for _ in range(1000):  # the handler raises Terminated here
        pass


@pytest.mark.usefixtures("signals_restored")
@pytest.mark.parametrize("cut, code, said", [(interrupt_at_first_generation, 130, "interrupted"),
                                              (sigterm_at_first_generation, 143, "terminated (SIGTERM)")])
def test_an_interrupted_run_says_how_it_goes_on_and_it_does(halfcar_native_fmu, tmp_path, monkeypatch, capsys, cut,
                                                            code, said):
    out = tmp_path / "run"
    arguments = ["--study", str(FMUS / "halfcar_native.toml"), "--out", str(out), "--pop-size", "8",
                 "--generations", "3", "--workers", "0"]
    with monkeypatch.context() as patched:
        patched.setattr(cli.Progress, "__call__", cut)
        assert cli.main(["run", "--fmu", str(halfcar_native_fmu), *arguments]) == code
    assert capsys.readouterr().err.splitlines()[-1] == \
        f"cosim-opt: {said}; the run can go on: cosim-opt resume {shlex.quote(str(out))}"
    assert cli.main(["resume", str(out), "--workers", "0"]) == 0
    assert (out / "pareto.csv").exists()


@pytest.mark.usefixtures("signals_restored")
def test_an_interrupted_doe_says_how_it_goes_on_and_it_does(halfcar_native_fmu, tmp_path, monkeypatch, capsys):
    out = tmp_path / "doe"
    with monkeypatch.context() as patched:
        patched.setattr(cli, "analysis_progress", lambda label: interrupt_at_first_generation)
        assert cli.main(["doe", "--fmu", str(halfcar_native_fmu), "--study", str(FMUS / "halfcar_native.toml"),
                         "--method", "lhs", "--samples", "8", "--out", str(out), "--workers", "0"]) == 130
    assert capsys.readouterr().err.splitlines()[-1] == \
        f"cosim-opt: interrupted; the run can go on: cosim-opt resume {shlex.quote(str(out))}"
    assert cli.main(["resume", str(out), "--workers", "0"]) == 0
    assert len((out / "doe.csv").read_text().splitlines()) == 9


@pytest.mark.usefixtures("signals_restored")
def test_a_command_without_a_run_directory_says_no_resume(monkeypatch, capsys):
    monkeypatch.setattr(cli, "_runs", interrupt_at_first_generation)
    assert cli.main(["runs"]) == 130
    assert capsys.readouterr().err == "cosim-opt: interrupted\n"


# -- Table-2: the paper's numbers beside the paper's question only ------------------------------

def summary_rows(study: Any) -> list[dict[str, Any]]:
    """Table-2 rows of the picks A-E and the reference, with made-up values of the study's names."""
    rows = []
    for k, design in enumerate(["A", "B", "C", "D", "E", "reference"]):
        rows.append({"design": design, "meaning": "pick", **{o.name: 0.5 + k for o in study.objectives},
                     report.NORM: 0.1 * k, **{d.parameter: d.low for d in study.design_variables}})
    return rows


def beside_the_paper(study: Any, tmp_path: Path) -> bool:
    md = report.write_summary(tmp_path, study, summary_rows(study))
    header = (tmp_path / "table2.csv").read_text().splitlines()[0]
    assert ("paper J1" in md) == ("paper_J1" in header)  # the markdown and the CSV agree
    return "paper_J1" in header


def iso8608_rms(study: Any) -> Any:
    """The half car over an ISO 8608 class C road, RMS objectives J1..J4, the paper's variables."""
    return dataclasses.replace(study, road=dataclasses.replace(study.road, kind="iso8608", iso_class="C"),
                               objectives=tuple(dataclasses.replace(o, metric="rms") for o in study.objectives))


def test_the_papers_columns_stand_beside_the_papers_question_whatever_the_names(tmp_path):
    assert beside_the_paper(paper_study(), tmp_path)
    assert beside_the_paper(load_study(ROOT / "examples" / "paper.toml"), tmp_path)
    assert beside_the_paper(load_study(ROOT / "examples" / "halfcar_split.toml"), tmp_path)  # component names


def test_the_papers_columns_stay_out_of_another_question_with_the_papers_names(tmp_path):
    paper = paper_study()
    other_questions = {
        "an ISO 8608 road and RMS objectives": iso8608_rms(paper),
        "an ISO 8608 road": dataclasses.replace(paper, road=dataclasses.replace(paper.road, kind="iso8608")),
        "RMS objectives": dataclasses.replace(paper, objectives=iso8608_rms(paper).objectives),
        "a lower bump": dataclasses.replace(paper, road=dataclasses.replace(paper.road, amplitude_m=0.05)),
        "another speed": dataclasses.replace(paper, road=dataclasses.replace(paper.road, speed_m_s=15.0)),
        "a longer record": dataclasses.replace(paper, simulation=dataclasses.replace(paper.simulation,
                                                                                    stop_time_s=9.0)),
        "other bounds": dataclasses.replace(paper, design_variables=(
            DesignVariable("kf1", 5000.0, 30000.0), *paper.design_variables[1:])),
        "a maximised J1": dataclasses.replace(paper, objectives=(
            dataclasses.replace(paper.objectives[0], sense="max"), *paper.objectives[1:])),
        "a fixed mass": dataclasses.replace(paper, fixed_parameters={"M": 600.0}),
    }
    for what, study in other_questions.items():
        assert not beside_the_paper(study, tmp_path), what


def test_how_the_road_reaches_the_fmu_does_not_change_the_question(tmp_path):
    paper = paper_study()
    fed_alone = dataclasses.replace(paper, road=dataclasses.replace(
        paper.road, front_rate_input=None, rear_rate_input=None, front_curvature_input=None,
        rear_curvature_input=None))
    finer = dataclasses.replace(paper, simulation=dataclasses.replace(paper.simulation, step_s=0.001))
    assert beside_the_paper(fed_alone, tmp_path) and beside_the_paper(finer, tmp_path)


# -- model exchange: a constant input set once, the grid's memory counted ------------------------

def oscillator_description(tmp_path: Path) -> Any:
    from fmpy import read_model_description
    path = tmp_path / "modelDescription.xml"
    path.write_text(oscillator_xml(co_simulation=False))
    return read_model_description(str(path))


def test_a_constant_input_is_handed_to_fmpy_once_a_varying_one_as_its_table(tmp_path, monkeypatch):
    import fmpy
    calls: list[dict[str, Any]] = []

    def simulate_fmu(filename: str, **kwargs: Any) -> np.ndarray:
        calls.append(kwargs)
        result = np.zeros(3, dtype=[("time", float), ("x", float)])
        result["time"] = [0.0, 0.5, 1.0]
        return result

    monkeypatch.setattr(fmpy, "simulate_fmu", simulate_fmu)
    md, grid = oscillator_description(tmp_path), Grid(1.0, 0.01)
    for u in (np.full(grid.n_steps + 1, 0.5), np.sin(grid.times)):
        simulate_model_exchange(tmp_path, md, grid=grid, start_values={"k": 40.0}, inputs={"u": u}, outputs=["x"],
                                logger=None, debug_logging=False)
    constant, varying = calls
    assert constant["input"] is None and constant["start_values"] == {"k": 40.0, "u": 0.5}
    assert varying["start_values"] == {"k": 40.0}
    np.testing.assert_array_equal(varying["input"]["u"], np.sin(grid.times))


@pytest.fixture(scope="module")
def oscillators(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("oscillators")
    return {kind: build_native_fmu(FMUS / "oscillator_me.c", oscillator_xml(co_simulation=kind == "both"),
                                   "oscillator", d / f"osc_{kind}.fmu") for kind in ("me", "both")}


@pytest.mark.slow
def test_the_model_exchange_path_gives_fmpys_outputs_for_a_constant_input(oscillators, tmp_path):
    """The accuracy that benchmarks/bench_model_exchange.py times: the runner's outputs are those
    of fmpy.simulate_fmu with the constant as a start value, to 1e-12 of the amplitude."""
    from fmpy import extract, simulate_fmu
    grid = Grid(5.0, 0.01)
    with FmuRunner(oscillators["me"]) as runner:
        Y = runner.simulate(grid=grid, parameters={"k": 40.0, "c": 1.0}, inputs={"u": np.full(grid.n_steps + 1, 0.5)},
                            outputs=["x"])
    direct = simulate_fmu(extract(str(oscillators["me"]), unzipdir=str(tmp_path / "fmu")), validate=False,
                          start_time=0.0, stop_time=grid.stop_time_s, solver=SOLVER,
                          relative_tolerance=RELATIVE_TOLERANCE, output_interval=grid.step_s,
                          fmi_type="ModelExchange", start_values={"k": 40.0, "c": 1.0, "u": 0.5}, output=["x"])
    x = np.interp(grid.output_times, direct["time"], direct["x"])
    assert np.ptp(x) > 0.01  # it moves: u = 0.5 pulls x from 0.1 towards 0.0125
    np.testing.assert_allclose(Y[:, 0], x, rtol=0, atol=1e-12 * np.ptp(x))


@pytest.mark.slow
def test_a_model_exchange_grid_is_held_to_the_memory_limit_with_fmpys_record(oscillators, monkeypatch):
    """10 million output steps: 0.5 GB of the study's arrays, 1.5 GB more that FMPy keeps for a
    model-exchange FMU; on a machine whose limit is 1 GiB, the co-simulation runs, the model
    exchange is refused before anything runs."""
    memory = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    monkeypatch.setattr(checks, "MEMORY_FRACTION", 2**30 / memory)
    study = study_from_dict({
        "name": "long", "simulation": {"stop_time_s": 1e5, "step_s": 0.01, "output_interval_s": 0.01},
        "inputs": [{"input": "u", "signal": "constant", "value": 0.5}],
        "design_variables": [{"parameter": "k", "low": 10.0, "high": 50.0}],
        "objectives": [{"name": "f", "output": "x", "metric": "peak"}]})
    with Evaluator.open(study, oscillators["both"]) as evaluator:
        assert not evaluator.runner.model_exchange
    with pytest.raises(StudyError) as refused:
        Evaluator.open(study, oscillators["me"])
    assert "GiB of arrays (with FMPy's record of the model-exchange FMU's outputs" in str(refused.value)
