"""Discrete design variables (Integer, Boolean, Enumeration) and a state's start value as a
design variable: the study's checks, a genetic algorithm that keeps every design on the grid
(on an analytic mixed problem with a known front, through the ask/tell loop), the samplers,
the refusals, the files; and, slow, a native FMU that really receives the integers."""
from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from pymoo.core.problem import Problem

from cosim_opt.campaigns import doe, sensitivity
from cosim_opt.campaigns.meta import Plan
from cosim_opt.errors import StudyError
from cosim_opt.fmi.model import Variable
from cosim_opt.optimisers import algorithms
from cosim_opt.optimisers.algorithms import new_algorithm, problems_with
from cosim_opt.optimisers.loop import optimise
from cosim_opt.optimisers.pareto import non_dominated
from cosim_opt.optimisers.settings import Settings
from cosim_opt.outputs import export
from cosim_opt.problem.checks import consistency_problems
from cosim_opt.problem.fmu_checks import fmu_problems
from cosim_opt.problem.objectives import Objective
from cosim_opt.problem.study import DesignVariable, Study, paper_study
from cosim_opt.problem.study_file import study_from_dict
from test_algorithm_seam import FakeRunner, FakeStore

FMUS = Path(__file__).parent / "fmus"

MIXED = (DesignVariable("x", 0.0, 1.0), DesignVariable("n", 1.0, 5.0, type="integer"),
         DesignVariable("b", 0.0, 1.0, type="boolean"))


def mixed_study() -> Study:
    return dataclasses.replace(paper_study(), design_variables=MIXED,
                               objectives=(Objective("f1", "y1"), Objective("f2", "y2")))


class Mixed(Problem):
    """f1 = n (1 + b), f2 = 6 / n + x + b: b = 1 and x > 0 only make things worse, so the front
    is n = 1..5 with b = 0 and x -> 0: five points (n, 6 / n)."""

    def __init__(self) -> None:
        super().__init__(n_var=3, n_obj=2, xl=np.array([0.0, 1.0, 0.0]), xu=np.array([1.0, 5.0, 1.0]))

    def _evaluate(self, X: np.ndarray, out: dict, *args, **kwargs) -> None:
        x, n, b = X[:, 0], X[:, 1], X[:, 2]
        out["F"] = np.column_stack([n * (1 + b), 6 / n + x + b])


def on_grid(X: np.ndarray) -> bool:
    n, b = X[:, 1], X[:, 2]
    return bool(np.all(n == np.rint(n)) and np.all((1 <= n) & (n <= 5)) and np.all(np.isin(b, (0.0, 1.0))))


@pytest.mark.parametrize("name", ["nsga2", "smsemoa"])
def test_a_genetic_algorithm_proposes_only_designs_on_the_grid_and_finds_the_discrete_front(name):
    store = FakeStore()
    runner = FakeRunner(Mixed())
    optimise(mixed_study(), runner, Settings(algorithm=name, pop_size=20, generations=15, seed=2), store)
    X = np.array(runner.simulated)
    assert on_grid(X)  # sampled, crossed and mutated: every design the runner saw
    assert len(np.unique(X[:, 0])) > 20  # the Real column is not rounded
    F = np.array([e.f for e in store.evaluations()])
    front = np.array([e.x for e in store.evaluations()])[non_dominated(F)]
    assert sorted(set(front[:, 1])) == [1, 2, 3, 4, 5]
    assert np.all(front[:, 2] == 0)
    assert np.all(front[:, 0] < 0.1)


def test_without_the_repair_the_same_operators_leave_the_grid():
    """The test above can fail: pymoo's operators alone propose fractional n and b."""
    study = mixed_study()
    all_real = dataclasses.replace(study, design_variables=tuple(dataclasses.replace(d, type="real") for d in MIXED))
    algorithm = new_algorithm(all_real, Settings(pop_size=20, seed=2))
    assert not on_grid(algorithm.ask())


def test_a_mixed_run_resumes_from_its_saved_state_as_if_never_stopped():
    settings = Settings(pop_size=12, generations=4, seed=5)
    whole = FakeStore()
    optimise(mixed_study(), FakeRunner(Mixed()), settings, whole)

    class Killed(Exception):
        pass

    def kill(record, settings):
        if record.number == 2:
            raise Killed

    store = FakeStore()
    with pytest.raises(Killed):
        optimise(mixed_study(), FakeRunner(Mixed()), settings, store, on_generation=kill)
    optimise(mixed_study(), FakeRunner(Mixed()), settings, store)  # the pickled state, repair and all
    assert [e.x.tolist() for _, e in store.rows] == [e.x.tolist() for _, e in whole.rows]


def test_a_first_generation_gives_every_whole_value_an_equal_share_ends_included():
    X = new_algorithm(mixed_study(), Settings(pop_size=1000, seed=4)).ask()
    counts = np.bincount(X[:, 1].astype(int))[1:]
    # equal shares: about 200 each (sd 13); rounding over [1, 5] itself would give the ends 125
    assert len(counts) == 5 and counts.min() > 160 and counts.max() < 240, counts


def test_an_all_real_study_gets_no_repair():
    from pymoo.core.repair import NoRepair
    algorithm = new_algorithm(paper_study(), Settings(pop_size=8, seed=1))
    assert type(algorithm.algorithm.repair) is NoRepair


def test_the_surrogate_refuses_discrete_variables_naming_nsga2():
    problems = problems_with(Settings(algorithm="surrogate"), mixed_study())
    assert len(problems) == 1 and "n, b take whole numbers" in problems[0] and "nsga2" in problems[0]
    assert problems_with(Settings(algorithm="surrogate"), paper_study()) == []


# -- the study's checks --------------------------------------------------------------
def study_text(entry: str) -> str:
    return f"""name = "d"
[[design_variables]]
parameter = "kf1"
low = 1.0
high = 2.0

[[design_variables]]
{entry}

[[objectives]]
name = "J1"
output = "y"
metric = "rms"
"""


@pytest.mark.parametrize("entry, expected", [
    ('parameter = "n"\ntype = "integer"\nlow = 0.5\nhigh = 4',
     "(line 8): [[design_variables]] n: an integer takes whole numbers: low = 0.5 is not one (e.g. low = 1, high = 4)"),
    ('parameter = "flag"\ntype = "boolean"\nlow = 0\nhigh = 2',
     "(line 8): [[design_variables]] flag: a boolean takes 0 (false) and 1 (true): low = 0, high = 1, "
     "not low = 0, high = 2"),
    ('parameter = "mode"\ntype = "enumeration"\nlow = 1\nhigh = 2.5',
     "[[design_variables]] mode: an enumeration takes whole numbers: high = 2.5 is not one"),
    ('parameter = "n"\ntype = "int"\nlow = 1\nhigh = 4', "type = 'int' is not one of real, integer, boolean, "
                                                         "enumeration (did you mean 'integer'?)"),
])
def test_a_discrete_variable_with_bounds_it_cannot_take_is_refused_naming_its_line(entry, expected):
    import tomllib
    text = study_text(entry)
    with pytest.raises(StudyError) as error:
        study_from_dict(tomllib.loads(text), source="d.toml", text=text)
    assert len(error.value.problems) == 1
    assert expected in error.value.problems[0], error.value.problems[0]


def test_whole_bounds_written_as_floats_are_fine_and_the_study_round_trips(tmp_path):
    import tomllib
    from cosim_opt.problem.study_file import load_study, write_study
    text = study_text('parameter = "n"\ntype = "integer"\nlow = 1.0\nhigh = 4')
    study = study_from_dict(tomllib.loads(text), source="d.toml", text=text)
    assert study.design_variables[1] == DesignVariable("n", 1.0, 4.0, type="integer")
    assert consistency_problems(study) == []
    write_study(study, tmp_path / "s.toml")
    assert load_study(tmp_path / "s.toml").design_variables == study.design_variables


def variable(name: str, type: str = "Real", causality: str = "parameter", initial: str | None = "exact",
             items: tuple[int, ...] = (), variability: str = "fixed") -> Variable:
    return Variable(name, 0, causality, variability, type, None, "1", None, None, None, initial, items)


VARIABLES = {"kf1": variable("kf1"), "n": variable("n", "Integer"), "flag": variable("flag", "Boolean"),
             "mode": variable("mode", "Enumeration", items=(1, 2, 5)), "h": variable("h", causality="local",
                                                                                  variability="continuous"),
             "v": variable("v", causality="local", initial="calculated", variability="continuous"),
             "k32": variable("k32", "Int32"), "label": variable("label", "String"),
             "y": variable("y", causality="output", initial="calculated", variability="continuous"),
             "u": variable("u", causality="input", variability="continuous")}


def problems_of(*dvs: DesignVariable, fixed: dict[str, float] | None = None) -> list[str]:
    study = dataclasses.replace(paper_study(), road=None, design_variables=dvs, fixed_parameters=fixed or {},
                                objectives=(Objective("J", "y", "rms"),))
    return fmu_problems(study, VARIABLES, fmu_name="m.fmu")


def test_a_design_variable_may_set_any_integer_boolean_enumeration_or_state_start_value():
    assert problems_of(DesignVariable("n", 1, 4, type="integer"), DesignVariable("flag", 0, 1, type="boolean"),
                       DesignVariable("mode", 1, 2, type="enumeration"), DesignVariable("h", 1, 10),
                       DesignVariable("k32", -3, 3, type="integer"),
                       DesignVariable("kf1", 1, 3, type="integer")) == []  # a Real varied in whole numbers


@pytest.mark.parametrize("dv, expected", [
    (DesignVariable("n", 1, 4), 'design variable n: it is Integer in m.fmu: give type = "integer" in its '
                                "[[design_variables]] entry"),
    (DesignVariable("flag", 0, 1, type="integer"), 'it is Boolean in m.fmu: give type = "boolean"'),
    (DesignVariable("kf1", 0, 1, type="boolean"), "type = 'boolean' needs a Boolean variable and it is Real in "
                                                  'm.fmu: leave type out (real), or type = "integer"'),
    (DesignVariable("mode", 1, 5, type="enumeration"), "design variable mode: 3, 4 between low and high are no "
                                                       "item of its enumeration in m.fmu (its items: 1, 2, 5)"),
    (DesignVariable("v", 0, 1), "design variable v: 'v' is 'local' in m.fmu, not a parameter or a start value "
                                "(initial=\"exact\") (its initial is 'calculated')"),
    (DesignVariable("y", 0, 1), "design variable y: 'y' is 'output' in m.fmu, not a parameter or a start value"),
    (DesignVariable("label", 0, 1), "design variable label: it is a String in m.fmu"),
    (DesignVariable("u", 0, 1), "design variable u: 'u' is 'input' in m.fmu, not a parameter or a start value"),
])
def test_a_design_variable_that_does_not_fit_its_fmu_variable_is_refused(dv, expected):
    problems = problems_of(dv)
    assert len(problems) == 1 and expected in problems[0], problems


def test_an_enumeration_over_a_huge_or_infinite_span_is_refused_without_scanning_it():
    assert problems_of(DesignVariable("mode", 1, 1e15, type="enumeration")) == [
        "design variable mode: 3, 4, 6, 7, 8 between low and high are no item of its enumeration in m.fmu "
        "(its items: 1, 2, 5)"]
    study = dataclasses.replace(paper_study(), design_variables=(DesignVariable("mode", 1, np.inf, type="enumeration"),))
    assert "design variable mode: bounds must be finite numbers" in consistency_problems(study)
    assert problems_of(DesignVariable("mode", 1, np.inf, type="enumeration")) == []  # said by the study's checks


def test_a_fixed_parameter_of_a_discrete_type_must_be_a_whole_number():
    assert problems_of(DesignVariable("kf1", 1, 2), fixed={"n": 2.5, "flag": 2.0, "mode": 2.0}) == [
        "fixed parameter n = 2.5: it is Integer in m.fmu, which takes whole numbers",
        "fixed parameter flag = 2.0: it is Boolean in m.fmu, which takes 0 (false) or 1 (true)"]


class RecordingInstance:
    """An fmpy instance's setters, recorded."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, list[int], list]] = []

    def __getattr__(self, setter: str):
        return lambda refs, values: self.calls.append((setter, refs, values))


@pytest.mark.parametrize("fmi3, types, setters", [
    (False, ["Real", "Integer", "Boolean", "Enumeration"], ["setReal", "setInteger", "setBoolean", "setInteger"]),
    (True, ["Float64", "Int32", "Boolean", "Enumeration", "UInt8"],
     ["setFloat64", "setInt32", "setBoolean", "setInt64", "setUInt8"]),
])
def test_each_start_value_goes_through_the_setter_of_its_type(fmi3, types, setters):
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave
    from cosim_opt.fmi.runner import FmuRunner
    runner = object.__new__(FmuRunner)  # no FMU: only what setting start values reads
    runner.fmi3, runner.path = fmi3, Path("m.fmu")
    runner.variables = {f"v{i}": Variable(f"v{i}", 10 + i, "parameter", "fixed", t, None, None, None, None, None)
                        for i, t in enumerate(types)}
    instance = RecordingInstance()
    runner.set_start_values(instance, {f"v{i}": 1.0 for i in range(len(types))})
    assert all(hasattr(FMU3Slave if fmi3 else FMU2Slave, setter) for setter in setters)  # fmpy's own names
    by_setter: dict[str, list] = {}
    for setter, refs, values in instance.calls:
        by_setter.setdefault(setter, []).extend(zip(refs, values))
    expected: dict[str, list] = {}
    for i, (t, setter) in enumerate(zip(types, setters)):
        expected.setdefault(setter, []).append((10 + i, True if t == "Boolean" else 1))
    assert by_setter == expected
    assert [type(v) for _, _, values in instance.calls for v in values] == \
        [float if s in ("setReal", "setFloat64") else bool if s == "setBoolean" else int
         for s in instance_order(instance)]
    with pytest.raises(Exception, match="v1 is .* in m.fmu: 2.5 is not a whole number"):
        runner.set_start_values(RecordingInstance(), {"v1": 2.5})


def instance_order(instance: RecordingInstance) -> list[str]:
    return [setter for setter, _, values in instance.calls for _ in values]


# -- sampling --------------------------------------------------------------------------
def test_lhs_gives_each_whole_value_of_a_discrete_variable_an_equal_share():
    X = doe.sample(mixed_study(), Plan("doe", "lhs", 500, 4))
    assert on_grid(X)
    assert np.bincount(X[:, 1].astype(int))[1:].tolist() == [100] * 5  # LHS strata: exactly one fifth each
    assert np.bincount(X[:, 2].astype(int)).tolist() == [250, 250]
    assert len(np.unique(X[:, 0])) == 500


def test_sobol_and_factorial_samples_are_on_the_grid():
    study = mixed_study()
    assert on_grid(doe.sample(study, Plan("doe", "sobol", 64, 1)))
    assert on_grid(sensitivity.sample(study, Plan("sensitivity", "sobol", 64, 1)))
    factorial = doe.sample(study, Plan("doe", "factorial", 27, 1))  # 3 levels: n 1, 3, 5; b 0, 1
    assert on_grid(factorial) and len(factorial) == 3 * 3 * 2
    assert sorted(set(factorial[:, 1])) == [1, 3, 5]


def test_sobol_indices_of_a_discrete_variable_match_their_analytic_values():
    """f = n + 2 b over n uniform on 1..5 and b on 0, 1: Var(n) = 2, Var(2b) = 1, so S_n = 2/3."""
    from SALib.analyze import sobol
    study = mixed_study()
    plan = Plan("sensitivity", "sobol", 4096, 1)
    X = sensitivity.sample(study, plan)
    r = sobol.analyze(sensitivity.salib_problem(study), X[:, 1] + 2 * X[:, 2], calc_second_order=False, seed=1)
    assert r["S1"] == pytest.approx([0, 2 / 3, 1 / 3], abs=0.03)


def test_morris_refuses_discrete_variables_and_says_what_to_use():
    problems = sensitivity.discrete_problems(mixed_study(), Plan("sensitivity", "morris", 10, 1))
    assert problems == ["--method morris: its elementary effects need continuous variables and n, b take whole "
                        "numbers only; use --method sobol (Sobol' indices hold for discrete variables)"]
    assert sensitivity.discrete_problems(paper_study(), Plan("sensitivity", "morris", 10, 1)) == []


# -- files -------------------------------------------------------------------------------
def test_the_ssv_export_writes_integers_and_booleans_as_such_and_reads_back(tmp_path):
    from cosim_opt.problem.parameter_sets import read_parameter_set
    values = export.parameter_values(mixed_study(), {"x": 0.25, "n": 3.0, "b": 1.0})
    assert values == {"x": 0.25, "n": 3, "b": True} and type(values["n"]) is int
    text = export.ssv_text("d", values)
    assert '<ssv:Integer value="3"/>' in text and '<ssv:Boolean value="true"/>' in text
    (tmp_path / "d.ssv").write_text(text)
    read = read_parameter_set(tmp_path / "d.ssv")  # valid against the SSP schema
    assert {k: v.value for k, v in read.values.items()} == {"x": 0.25, "n": 3.0, "b": 1.0}
    assert "n = 3\nb = 1\n" in export.toml_text("d", values)


# -- a native FMU that really receives them ----------------------------------------------
DISCRETE_XML = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="discrete" guid="{5b7e0c1a-discrete-test}"
    generationTool="gcc (cosim-opt tests)" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="discrete" canHandleVariableCommunicationStepSize="true"/>
  <TypeDefinitions>
    <SimpleType name="Mode"><Enumeration><Item name="one" value="1"/><Item name="two" value="2"/>
      <Item name="three" value="3"/></Enumeration></SimpleType>
  </TypeDefinitions>
  <ModelVariables>
    <ScalarVariable name="h" valueReference="0" causality="local" variability="continuous" initial="exact"><Real start="10"/></ScalarVariable>
    <ScalarVariable name="v" valueReference="1" causality="local" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="2" causality="output" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="z" valueReference="3" causality="output" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="n" valueReference="0" causality="parameter" variability="fixed"><Integer start="2"/></ScalarVariable>
    <ScalarVariable name="mode" valueReference="1" causality="parameter" variability="fixed"><Enumeration declaredType="Mode" start="1"/></ScalarVariable>
    <ScalarVariable name="doubled" valueReference="0" causality="parameter" variability="fixed"><Boolean start="false"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="3"/><Unknown index="4"/></Outputs>
  </ModelStructure>
</fmiModelDescription>
"""

DISCRETE_STUDY = """name = "drop"

[simulation]
stop_time_s = 0.1
step_s = 0.01
output_interval_s = 0.01

[[design_variables]]
parameter = "n"
type = "integer"
low = 1
high = 4

[[design_variables]]
parameter = "doubled"
type = "boolean"
low = 0
high = 1

[[design_variables]]
parameter = "mode"
type = "enumeration"
low = 1
high = 3

[[design_variables]]
parameter = "h"
low = 1.0
high = 10.0
label = "drop height (a state's start value)"

[[objectives]]
name = "J1"
output = "y"
metric = "max"

[[objectives]]
name = "J2"
output = "z"
metric = "max"
"""


@pytest.fixture(scope="module")
def discrete_fmu(tmp_path_factory) -> Path:
    from native_fmus import build_native_fmu
    folder = tmp_path_factory.mktemp("discrete")
    return build_native_fmu(FMUS / "discrete_fmi2.c", DISCRETE_XML, "discrete", folder / "discrete.fmu")


@pytest.fixture
def study_file(tmp_path) -> Path:
    (tmp_path / "drop.toml").write_text(DISCRETE_STUDY)
    return tmp_path / "drop.toml"


def simulated(capsys, *argv: str) -> dict:
    from cosim_opt.cli import main
    capsys.readouterr()
    assert main(["simulate", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.slow
def test_simulate_sets_integers_booleans_enumerations_and_a_drop_height(discrete_fmu, study_file, tmp_path, capsys):
    base = ["--fmu", str(discrete_fmu), "--study", str(study_file), "--out", str(tmp_path / "sim")]
    # the FMU's start values: n = 2, doubled = false, mode = 1, h = 10 (z is largest at t = 0: h / n)
    result = simulated(capsys, *base)
    assert (result["J1"], result["J2"]) == (2.0, 10 / 2)
    result = simulated(capsys, *base, "--set", "n=3", "--set", "doubled=1", "--set", "mode=3", "--set", "h=6")
    assert (result["J1"], result["J2"]) == (3 * 2 * 3, 6 / 3)
    from cosim_opt.cli import main
    assert main(["simulate", *base, "--set", "n=2.5"]) != 0
    assert "--set n = 2.5: it is Integer in discrete.fmu, which takes whole numbers" in capsys.readouterr().err


@pytest.mark.slow
def test_a_run_keeps_every_design_on_the_grid_and_its_export_carries_the_integers(discrete_fmu, study_file,
                                                                                   tmp_path, capsys):
    from cosim_opt.cli import main
    out = tmp_path / "run"
    assert main(["run", "--fmu", str(discrete_fmu), "--study", str(study_file), "--out", str(out),
                 "--pop-size", "16", "--generations", "4", "--seed", "2", "--workers", "0"]) == 0
    with open(out / "pareto.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows
    for row in rows:
        n, doubled, mode = int(row["n"]), int(row["doubled"]), int(row["mode"])  # written as whole numbers
        assert 1 <= n <= 4 and doubled in (0, 1) and 1 <= mode <= 3
        assert float(row["J1"]) == n * (1 + doubled) * mode  # what the FMU computed from what it received
        assert float(row["J2"]) == pytest.approx(float(row["h"]) / n, rel=1e-12)
    with open(out / "table2.csv", newline="") as f:
        reference = next(r for r in csv.DictReader(f) if r["design"] == "reference")
    assert (reference["n"], reference["doubled"], reference["mode"], reference["h"]) == ("2", "0", "1", "10.0")
    assert main(["export", str(out), "--design", "0", "--out", str(tmp_path / "d.ssv")]) == 0
    text = (tmp_path / "d.ssv").read_text()
    assert f'name="n"><ssv:Integer value="{rows[0]["n"]}"/>' in text
    assert f'name="doubled"><ssv:Boolean value="{"true" if rows[0]["doubled"] == "1" else "false"}"/>' in text
    result = simulated(capsys, "--fmu", str(discrete_fmu), "--study", str(study_file), "--out", str(tmp_path / "s"),
                       "--parameters", str(tmp_path / "d.ssv"))
    assert result["J1"] == float(rows[0]["J1"])
    assert main(["run", "--fmu", str(discrete_fmu), "--study", str(study_file), "--out", str(tmp_path / "no"),
                 "--algorithm", "surrogate"]) != 0
    assert "choose nsga2" in capsys.readouterr().err and not (tmp_path / "no").exists()
