"""Systems of FMUs (SSP): what is read and refused (fast: FMUs that are only a model
description), and the master's answers against analytic ones (slow: native FMUs built with gcc)."""
from __future__ import annotations

import re
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.errors import FmuError, SimulationError
from cosim_opt.fmi.model import Grid
from cosim_opt.fmi.system import read_system
from cosim_opt.fmi.system_checks import system_problems

sys.path.insert(0, str(Path(__file__).parent))
from native_fmus import NATIVE3_XML, NATIVE_XML, build_native_fmu, write_ssp  # noqa: E402

FMUS = Path(__file__).parent / "fmus"


def description_only(dest: Path, *, inputs: tuple[str, ...] = ("u",), outputs: dict[str, str | None] | None = None,
                     tool: str = "gcc", types: dict[str, str] | None = None) -> Path:
    """An FMU archive holding only a model description (enough to read a system, not to run it).
    outputs: name -> its dependencies attribute ('' none, '1 2' those indices, None absent: all)."""
    outputs = {"y": ""} if outputs is None else outputs
    names = ["k", *inputs, *outputs]
    rows = ['<ScalarVariable name="k" valueReference="0" causality="parameter" variability="fixed"><Real start="1"/>'
            '</ScalarVariable>']
    for i, n in enumerate(names[1:], start=1):
        causality = "input" if n in inputs else "output"
        extra = "" if causality == "input" else ' initial="exact"'
        kind = (types or {}).get(n, "Real")
        variability = "continuous" if kind == "Real" else "discrete"
        rows.append(f'<ScalarVariable name="{n}" valueReference="{i}" causality="{causality}" variability="{variability}"'
                    f'{extra}><{kind} start="0"/></ScalarVariable>')
    unknowns = "".join(f'<Unknown index="{names.index(n) + 1}"' + ("" if d is None else f' dependencies="{d}"') + "/>"
                       for n, d in outputs.items())
    xml = (f'<?xml version="1.0"?><fmiModelDescription fmiVersion="2.0" modelName="{dest.stem}" guid="{{{dest.stem}}}" '
           f'generationTool="{tool}"><CoSimulation modelIdentifier="{dest.stem}"/><ModelVariables>{"".join(rows)}'
           f'</ModelVariables><ModelStructure><Outputs>{unknowns}</Outputs></ModelStructure></fmiModelDescription>')
    with zipfile.ZipFile(dest, "w") as z:
        z.writestr("modelDescription.xml", xml)
    return dest


def problems_of(tmp_path: Path, components: dict[str, Path], connections: list[tuple[str, str]],
                bindings: dict[str, dict[str, float]] | None = None) -> list[str]:
    system = read_system(write_ssp(tmp_path / "s.ssp", components, connections, bindings))
    try:
        return system_problems(system)
    finally:
        system.close()


def test_a_state_output_is_extrapolated_and_a_feed_through_output_ordered_before_its_consumer(tmp_path: Path) -> None:
    body = description_only(tmp_path / "body.fmu", inputs=("F",), outputs={"z": "", "acc": "2"})
    corner = description_only(tmp_path / "corner.fmu", inputs=("z_body",), outputs={"force": "2"})
    ssp = write_ssp(tmp_path / "car.ssp", {"body": body, "front": corner},
                    [("body.z", "front.z_body"), ("front.force", "body.F")], {"front": {"k": 2.5}})
    system = read_system(ssp)
    try:
        assert system_problems(system) == []
        assert system.order() == ["front", "body"]  # force feeds through: front steps first, body gets it fresh
        assert system.variables["front.k"].start == "2.5"  # the SSD's binding is the reference value
        assert system.variables["body.k"].start == "1"
        assert system.sources() == {"front.z_body": "body.z", "body.F": "front.force"}
    finally:
        system.close()


def test_a_cycle_of_direct_feed_through_is_refused_with_its_path(tmp_path: Path) -> None:
    a = description_only(tmp_path / "a.fmu", outputs={"y": None})  # no dependencies listed: all of them
    problems = problems_of(tmp_path, {"A": a, "B": a}, [("A.y", "B.u"), ("B.y", "A.u")])
    assert len(problems) == 1 and "algebraic loop" in problems[0]
    assert "A.y -> B.u -> B.y -> A.u -> A.y" in problems[0] or "B.y -> A.u -> A.y -> B.u -> B.y" in problems[0]


def test_a_cycle_through_a_state_is_no_algebraic_loop(tmp_path: Path) -> None:
    a = description_only(tmp_path / "a.fmu", outputs={"y": ""})
    assert problems_of(tmp_path, {"A": a, "B": a}, [("A.y", "B.u"), ("B.y", "A.u")]) == []


def test_each_connection_end_is_checked_by_name_causality_type_and_single_source(tmp_path: Path) -> None:
    a = description_only(tmp_path / "a.fmu", inputs=("u", "n"), outputs={"y": "", "count": ""},
                         types={"n": "Integer", "count": "Integer"})
    problems = problems_of(tmp_path, {"A": a, "B": a}, [
        ("C.y", "B.u"),  # no such component
        ("A.yy", "B.u"),  # no such variable
        ("A.u", "B.u"),  # from an input
        ("A.y", "B.u"), ("B.y", "B.u"),  # fed twice
        ("A.count", "B.n"),  # not real
    ])
    text = "\n".join(problems)
    assert "no component 'C' (the system has A, B)" in text
    assert "has no variable 'yy' (did you mean 'y'" in text
    assert "A.u is an input, and a connection goes from an output to an input" in text
    assert "B.u is fed twice, by A.y and by B.y" in text
    assert "it connects Integer to Integer" in text


def test_bindings_must_name_variables_and_two_pythonfmu_components_are_refused(tmp_path: Path) -> None:
    a = description_only(tmp_path / "a.fmu", tool="PythonFMU 0.6.5")
    b = description_only(tmp_path / "b.fmu", tool="PythonFMU 0.6.5")
    problems = problems_of(tmp_path, {"A": a, "B": b}, [], {"A": {"kk": 1.0}})
    text = "\n".join(problems)
    assert "component A binds kk, which a.fmu does not have" in text
    assert "one process cannot load more than one PythonFMU library" in text


def test_a_missing_component_fmu_and_an_invalid_ssd_are_named(tmp_path: Path) -> None:
    ssp = tmp_path / "s.ssp"
    with zipfile.ZipFile(ssp, "w") as z:
        z.writestr("SystemStructure.ssd", '<?xml version="1.0"?><ssd:SystemStructureDescription '
                   'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" version="1.0" name="s">'
                   '<ssd:System name="s"><ssd:Elements><ssd:Component name="A" source="resources/gone.fmu"/>'
                   '</ssd:Elements></ssd:System></ssd:SystemStructureDescription>')
    with pytest.raises(FmuError, match="component A's FMU 'resources/gone.fmu' is not in the archive"):
        read_system(ssp)
    with zipfile.ZipFile(ssp, "w") as z:
        z.writestr("SystemStructure.ssd", "<ssd:Nonsense xmlns:ssd='http://ssp-standard.org/SSP1/"
                   "SystemStructureDescription'/>")
    with pytest.raises(FmuError, match="not valid SSP 1.0"):
        read_system(ssp)


# -- the master, on native FMUs --------------------------------------------------------------

@pytest.fixture(scope="module")
def native(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """native.fmu (FMI 2: y = p q t, area = the integral of u, exact for u quadratic across a
    step) and native3.fmu (FMI 3: y = p t, area = the integral of u held across each step)."""
    folder = tmp_path_factory.mktemp("system-fmus")
    return {"native": build_native_fmu(FMUS / "native_fmi2.c", NATIVE_XML, "native", folder / "native.fmu"),
            "native3": build_native_fmu(FMUS / "native_fmi3.c", NATIVE3_XML, "native3", folder / "native3.fmu")}


def chain(native: dict[str, Path], tmp_path: Path, consumer: str = "native", p: float = 2.0,
          ssd_only: bool = False) -> Path:
    dest = tmp_path / ("chain.ssd" if ssd_only else "chain.ssp")
    return write_ssp(dest, {"A": native["native"], "B": native[consumer]}, [("A.y", "B.u")],
                     {"A": {"p": p, "q": 1.5}}, ssd_only=ssd_only)


def simulate(ssp: Path, *, master: str = "gauss-seidel", compiled: bool = True, step_s: float = 0.01,
             outputs: tuple[str, ...] = ("B.area",), parameters: dict[str, float] | None = None) -> np.ndarray:
    from cosim_opt.fmi.system_runner import SystemRunner

    grid = Grid(1.0, step_s)
    with SystemRunner(ssp, master=master) as runner:
        runner.use_compiled_loop = compiled
        return runner.simulate(grid=grid, parameters=parameters or {"B.p": 0.9},
                               inputs={"A.u": np.zeros(grid.n_steps + 1)}, outputs=list(outputs))


@pytest.mark.slow
@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
def test_gauss_seidel_hands_on_a_ramp_exactly(native: dict[str, Path], tmp_path: Path, compiled: bool) -> None:
    """A.y = p q t feeds B.u; B integrates it. A steps first, so B gets A's ramp through its
    values at t_k and t_k+1: B.area(t) = p q t^2 / 2 at every point."""
    area = simulate(chain(native, tmp_path), compiled=compiled)[:, 0]
    t = np.arange(101) * 0.01
    np.testing.assert_allclose(area, 2.0 * 1.5 * t ** 2 / 2, rtol=1e-12, atol=1e-15)


@pytest.mark.slow
@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
def test_jacobi_extrapolates_from_the_past_and_misses_only_the_first_step(native: dict[str, Path], tmp_path: Path,
                                                                          compiled: bool) -> None:
    """Under Jacobi B gets A.y extrapolated from past values: at the first step there is no
    past (the value held: B misses p q h^2 / 2 of area), from the second the line through the
    last two points is the ramp itself."""
    area = simulate(chain(native, tmp_path), master="jacobi", compiled=compiled)[:, 0]
    t = np.arange(101) * 0.01
    np.testing.assert_allclose(area[1:], 3.0 * t[1:] ** 2 / 2 - 3.0 * 0.01 ** 2 / 2, rtol=1e-12)


@pytest.mark.slow
def test_the_compiled_master_makes_the_python_loops_calls(native: dict[str, Path], tmp_path: Path) -> None:
    ssp = chain(native, tmp_path)
    outputs = ("B.area", "B.u_mid", "B.last_du", "A.y")
    for master in ("gauss-seidel", "jacobi"):
        np.testing.assert_array_equal(simulate(ssp, master=master, outputs=outputs),
                                      simulate(ssp, master=master, compiled=False, outputs=outputs))


@pytest.mark.slow
@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
def test_fmi2_and_fmi3_components_mixed(native: dict[str, Path], tmp_path: Path, compiled: bool) -> None:
    """An FMI 3 consumer cannot interpolate: Gauss-Seidel holds the source's newest value
    across the step, so its area is h * sum of p q t_k+1: p q (T^2 + T h) / 2."""
    area = simulate(chain(native, tmp_path, consumer="native3"), compiled=compiled)[-1, 0]
    assert area == pytest.approx(3.0 * (1.0 + 0.01) / 2, rel=1e-12)


@pytest.mark.slow
def test_an_ssd_beside_its_fmus_runs_as_its_archive_does(native: dict[str, Path], tmp_path: Path) -> None:
    archive = simulate(chain(native, tmp_path))
    (tmp_path / "bare").mkdir()
    np.testing.assert_array_equal(simulate(chain(native, tmp_path / "bare", ssd_only=True)), archive)


@pytest.mark.slow
@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
def test_a_failing_component_fails_the_design_with_its_name(native: dict[str, Path], tmp_path: Path,
                                                             compiled: bool) -> None:
    """native.fmu returns fmi2Error from t = 0.05 s when p < 0.2."""
    with pytest.raises(SimulationError, match=r"component B \(native.fmu\): fmi2DoStep failed with status 3") as e:
        simulate(chain(native, tmp_path), compiled=compiled, parameters={"B.p": 0.1})
    assert e.value.time_s == pytest.approx(0.05) and e.value.function == "fmi2DoStep"
    assert simulate(chain(native, tmp_path), compiled=compiled)[-1, 0] == pytest.approx(1.5)  # the next runs


@pytest.mark.slow
def test_an_input_both_connected_and_fed_is_refused(native: dict[str, Path], tmp_path: Path) -> None:
    from cosim_opt.fmi.system_runner import SystemRunner

    with SystemRunner(chain(native, tmp_path)) as runner, pytest.raises(FmuError, match="B.u: connected in chain.ssp"):
        runner.simulate(grid=Grid(0.1, 0.01), parameters={}, inputs={"B.u": np.zeros(11)}, outputs=["B.area"])


def test_a_study_names_a_system_with_system_and_not_both(tmp_path: Path) -> None:
    from cosim_opt.errors import StudyError
    from cosim_opt.problem.study_file import study_from_dict

    base = {"simulation": {"stop_time_s": 1.0, "step_s": 0.01, "output_interval_s": 0.01},
            "design_variables": [{"parameter": "A.p", "low": 1.0, "high": 2.0}],
            "objectives": [{"name": "J", "output": "B.area", "metric": "max"}]}
    assert study_from_dict({**base, "system": "car.ssp"}).fmu == "car.ssp"
    with pytest.raises(StudyError, match="system = 'car.fmu': a system is an .ssp archive or an .ssd file"):
        study_from_dict({**base, "system": "car.fmu"})
    with pytest.raises(StudyError, match="give 'fmu' \\(one FMU\\) or 'system'"):
        study_from_dict({**base, "system": "car.ssp", "fmu": "car.fmu"})


def test_the_command_line_takes_a_system_only_as_one(capsys: pytest.CaptureFixture[str]) -> None:
    from cosim_opt.cli import main

    with pytest.raises(SystemExit) as e:
        main(["simulate", "--system", "car.fmu"])
    assert e.value.code == 2 and "--system car.fmu: a system is an .ssp archive or an .ssd file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["simulate", "--system", "car.ssp", "--fmu", "car.fmu"])
    assert "not allowed with argument" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
def test_a_component_that_asks_to_stop_ends_the_design_with_its_name(tmp_path: Path, compiled: bool) -> None:
    """stop_fmi2.c returns fmi2Discard with fmi2Terminated true from t_stop on."""
    from native_fmus import stop2_xml

    from cosim_opt.fmi.system_runner import SystemRunner

    stop = build_native_fmu(FMUS / "stop_fmi2.c", stop2_xml(), "stop2", tmp_path / "stop2.fmu")
    ssp = write_ssp(tmp_path / "stops.ssp", {"S": stop}, [], {"S": {"t_stop": 0.3}})
    with SystemRunner(ssp) as runner, pytest.raises(SimulationError, match=r"stopped early: component S \(stop2.fmu\)"
                                                    r": the FMU terminated at t = 0.3") as e:
        runner.use_compiled_loop = compiled
        runner.simulate(grid=Grid(1.0, 0.01), parameters={}, inputs={"S.u": np.zeros(101)}, outputs=["S.y"])
    assert e.value.time_s == pytest.approx(0.3)


def test_inspect_shows_a_systems_components_wiring_order_and_open_inputs(tmp_path: Path,
                                                                          capsys: pytest.CaptureFixture[str]) -> None:
    from cosim_opt.cli import main

    body = description_only(tmp_path / "body.fmu", inputs=("F",), outputs={"z": ""})
    corner = description_only(tmp_path / "corner.fmu", inputs=("z_body", "z_road"), outputs={"force": "2"})
    ssp = write_ssp(tmp_path / "car.ssp", {"body": body, "front": corner},
                    [("body.z", "front.z_body"), ("front.force", "body.F")])
    assert main(["inspect", "--system", str(ssp)]) == 0
    out = capsys.readouterr().out
    assert "2 components, 2 connections" in out and "  body.z -> front.z_body" in out
    assert "stepping order (Gauss-Seidel): front, body" in out
    assert "open inputs (a study's signals feed them, or they keep their start values): front.z_road" in out
    assert "front.force" in out.split("outputs")[1]


@pytest.mark.slow
def test_a_step_off_a_components_fixed_step_is_refused_naming_the_component(tmp_path: Path) -> None:
    from native_fmus import stop2_xml

    from cosim_opt.errors import StudyError
    from cosim_opt.problem.evaluator import Evaluator
    from cosim_opt.problem.study_file import study_from_dict

    fixed = build_native_fmu(FMUS / "stop_fmi2.c", stop2_xml(variable_step=False, step_s=0.01), "stop2",
                             tmp_path / "stop2.fmu")
    ssp = write_ssp(tmp_path / "fixed.ssp", {"S": fixed}, [])
    study = study_from_dict({"simulation": {"stop_time_s": 0.1, "step_s": 0.005, "output_interval_s": 0.01},
                             "design_variables": [{"parameter": "S.t_stop", "low": 0.5, "high": 1.0}],
                             "objectives": [{"name": "J", "output": "S.y", "metric": "max"}]})
    for model, name in ((ssp, "component S (stop2.fmu)"), (fixed, "stop2.fmu")):
        with pytest.raises(StudyError, match=rf"step_s = 0.005 is not a whole multiple of {re.escape(name)}'s fixed "
                                             r"step 0.01 s"):
            Evaluator.open(study if model == ssp else study_from_dict(
                {**{"simulation": {"stop_time_s": 0.1, "step_s": 0.005, "output_interval_s": 0.01}},
                 "design_variables": [{"parameter": "t_stop", "low": 0.5, "high": 1.0}],
                 "objectives": [{"name": "J", "output": "y", "metric": "max"}]}), model)


def test_the_master_is_chosen_in_the_simulation_table_and_checked() -> None:
    from cosim_opt.problem.checks import consistency_problems
    from cosim_opt.problem.study_file import study_from_dict

    def study(master: str, case_master: str | None = None) -> object:
        case = {"name": "other", "simulation": {"stop_time_s": 1.0, "step_s": 0.01, "output_interval_s": 0.01,
                                                **({"master": case_master} if case_master else {})}}
        return study_from_dict({"simulation": {"stop_time_s": 1.0, "step_s": 0.01, "output_interval_s": 0.01,
                                               "master": master},
                                "design_variables": [{"parameter": "A.p", "low": 1.0, "high": 2.0}],
                                "objectives": [{"name": "J", "output": "B.area", "metric": "max"}],
                                "load_cases": [case]})

    assert "simulation.master = 'jacobbi' must be one of 'gauss-seidel', 'jacobi' (did you mean 'jacobi'?)" in \
        "\n".join(consistency_problems(study("jacobbi")))  # type: ignore[arg-type]
    assert consistency_problems(study("jacobi", "jacobi")) == []  # type: ignore[arg-type]
    assert "load case 'other': simulation.master must be the study's" in \
        "\n".join(consistency_problems(study("jacobi", "gauss-seidel")))  # type: ignore[arg-type]


@pytest.mark.slow
def test_a_study_asking_for_jacobi_gets_it(native: dict[str, Path], tmp_path: Path) -> None:
    from cosim_opt.problem.evaluator import Evaluator
    from cosim_opt.problem.study_file import study_from_dict

    ssp = chain(native, tmp_path)
    for master, area in (("jacobi", 3.0 / 2 - 3.0 * 0.01 ** 2 / 2), ("gauss-seidel", 3.0 / 2)):
        study = study_from_dict({"simulation": {"stop_time_s": 1.0, "step_s": 0.01, "output_interval_s": 0.01,
                                                "master": master},
                                 "design_variables": [{"parameter": "B.p", "low": 0.85, "high": 1.0}],
                                 "objectives": [{"name": "J", "output": "B.area", "metric": "max"}]})
        with Evaluator.open(study, ssp) as evaluator:
            assert evaluator.runner.loop_info["master"] == master
            assert evaluator.objectives(np.array([0.9]))[0] == pytest.approx(area, rel=1e-12)


def test_table2_sets_the_papers_values_beside_the_papers_question_only() -> None:
    """The split half car asks the paper's question under other names; the semi-active study
    (other design variables) does not, whatever its objectives are called."""
    from cosim_opt.outputs.report import is_paper_study
    from cosim_opt.problem.study import paper_study
    from cosim_opt.problem.study_file import load_study

    examples = Path(__file__).parent.parent / "examples"
    assert is_paper_study(paper_study())
    assert is_paper_study(load_study(examples / "halfcar_split.toml"))
    assert not is_paper_study(load_study(examples / "semi_active.toml"))
