"""Hard edges, round 5 (issue 29): declared bounds that FMPy does not hand over (an FMI 3
unsigned integer's, a declared type's), integers that float64 cannot hold, bindings of a type
the variable lacks, and messages that name the entry and line they are about."""
from __future__ import annotations

import dataclasses
import math
import tempfile
import tomllib
import zipfile
from pathlib import Path

import pytest

from cosim_opt.cli import parse_assignments
from cosim_opt.errors import StudyError
from cosim_opt.fmi.model import describe_fmu, read_variables
from cosim_opt.problem.fmu_checks import fmu_problems, override_problems, value_problems
from cosim_opt.fmi.system import read_system
from cosim_opt.fmi.system_checks import system_problems
from cosim_opt.problem.parameter_sets import in_fmu_units, read_parameter_set
from cosim_opt.problem.study_file import load_study, study_from_dict
from test_edges_systems import component, connector, problems_of, system_file
from cosim_opt.problem.signal_checks import signal_warnings
from cosim_opt.problem.signals import Input
from cosim_opt.problem.study import DesignVariable, Simulation, paper_study


def fmu_of(xml: str, path: Path) -> Path:
    """An FMU holding only its model description: enough to read its variables, no build."""
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("modelDescription.xml", xml)
    return path


def describe_fmu_of(xml: str):
    with tempfile.TemporaryDirectory() as folder:
        return describe_fmu(fmu_of(xml, Path(folder) / "m.fmu"))


FMI3_XML = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="ints3" instantiationToken="{ints3}">
  <CoSimulation modelIdentifier="ints3"/>
  <TypeDefinitions><UInt16Type name="Gear" min="1" max="6"/></TypeDefinitions>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <UInt32 name="u32" valueReference="1" causality="parameter" variability="fixed" start="3" min="1" max="10"/>
    <UInt8 name="u8" valueReference="2" causality="parameter" variability="fixed" start="3" max="200"/>
    <UInt16 name="gear" valueReference="3" declaredType="Gear" causality="parameter" variability="fixed" start="2"/>
    <Int64 name="i64" valueReference="4" causality="parameter" variability="fixed" start="3"/>
  </ModelVariables>
  <ModelStructure/>
</fmiModelDescription>
"""

FMI2_XML = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="typed" guid="{typed}">
  <CoSimulation modelIdentifier="typed"/>
  <TypeDefinitions>
    <SimpleType name="Count"><Integer min="1" max="4"/></SimpleType>
    <SimpleType name="Height"><Real min="0" max="20"/></SimpleType>
  </TypeDefinitions>
  <ModelVariables>
    <ScalarVariable name="n" valueReference="0" causality="parameter" variability="fixed"><Integer declaredType="Count" start="2"/></ScalarVariable>
    <ScalarVariable name="h" valueReference="1" causality="parameter" variability="fixed"><Real declaredType="Height" start="1" max="15"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure/>
</fmiModelDescription>
"""


# 1. an FMI 3 unsigned integer's declared min and max -----------------------------------------------
def test_an_fmi3_unsigned_integer_keeps_its_declared_min_and_max(tmp_path):
    variables = read_variables(describe_fmu(fmu_of(FMI3_XML, tmp_path / "ints3.fmu")))
    assert (variables["u32"].min, variables["u32"].max) == ("1", "10")
    assert (variables["u8"].min, variables["u8"].max) == (None, "200")
    assert override_problems({"u32": 11.0}, {"u32"}, variables, "ints3.fmu") == [
        "--set u32 = 11.0 is above its declared max 10"]
    assert override_problems({"u32": 10.0, "u8": 200.0}, {"u32", "u8"}, variables, "ints3.fmu") == []


# 2. min and max declared through a type -------------------------------------------------------------
def test_a_variable_without_min_or_max_takes_its_declared_types(tmp_path):
    fmi2 = read_variables(describe_fmu(fmu_of(FMI2_XML, tmp_path / "typed.fmu")))
    assert (fmi2["n"].min, fmi2["n"].max) == ("1", "4")
    assert (fmi2["h"].min, fmi2["h"].max) == ("0", "15")  # its own max wins over its type's
    assert override_problems({"n": 5.0}, {"n"}, fmi2, "typed.fmu") == ["--set n = 5.0 is above its declared max 4"]
    fmi3 = read_variables(describe_fmu(fmu_of(FMI3_XML, tmp_path / "ints3.fmu")))
    assert (fmi3["gear"].min, fmi3["gear"].max) == ("1", "6")


def test_a_design_variable_beyond_a_declared_types_max_is_refused(tmp_path):
    variables = read_variables(describe_fmu(fmu_of(FMI2_XML, tmp_path / "typed.fmu")))
    study = dataclasses.replace(paper_study(), road=None, inputs=(), objectives=(),
                                design_variables=(DesignVariable("n", 1, 6, type="integer"),))
    assert fmu_problems(study, variables, fmu_name="typed.fmu") == [
        "design variable n: high = 6 is above its declared max 4"]


# 4. the largest Int64 and UInt64 are no float64 --------------------------------------------------
@pytest.mark.parametrize("fmi_type, largest", [("Int64", 2**63 - 1), ("UInt64", 2**64 - 1)])
def test_the_largest_64_bit_integer_is_refused_naming_the_largest_that_can_be_set(fmi_type, largest):
    v = dataclasses.replace(read_variables(describe_fmu_of(FMI3_XML))["i64"], type=fmi_type)
    [problem] = value_problems("fixed parameter i64", float(largest), v, "ints3.fmu")
    settable = int(math.nextafter(float(largest), 0.0))
    assert "not representable as a float64" in problem and f"the largest value that can be set is {settable}" in problem
    assert value_problems("fixed parameter i64", float(settable), v, "ints3.fmu") == []
    assert float(settable) < largest < float(largest)  # what the message claims of float64


# 5. an integer that float64 would round -------------------------------------------------------------
STUDY = """
[simulation]
stop_time_s = 1.0
[[design_variables]]
parameter = "i64"
type = "integer"
low = 0
high = {high}
[fixed_parameters]
u64 = {fixed}
[[objectives]]
name = "J"
output = "y"
metric = "rms"
"""


def test_a_study_integer_that_float64_would_round_is_refused_at_load():
    text = STUDY.format(high=2**53 + 1, fixed=-(2**63) - 1)
    with pytest.raises(StudyError) as e:
        study_from_dict(tomllib.loads(text), source="s.toml", text=text)
    assert e.value.problems == [
        "s.toml: [[design_variables]] #1.high: 9007199254740993 is not representable as a float64, which values "
        "pass through in a study: the nearest it holds are 9007199254740992 and 9007199254740994",
        "s.toml (line 10): [fixed_parameters] u64: -9223372036854775809 is not representable as a float64, which "
        "values pass through in a study: the nearest it holds are -9223372036854777856 and -9223372036854775808"]
    text = STUDY.format(high=10**400, fixed=2**53)  # beyond every float64: no OverflowError
    with pytest.raises(StudyError, match=r"#1.high: an integer of 401 digits is beyond the largest float64"):
        study_from_dict(tomllib.loads(text), source="s.toml", text=text)
    text = STUDY.format(high=2**60, fixed=-(2**63))  # powers of two are float64s
    assert study_from_dict(tomllib.loads(text), text=text).fixed_parameters == {"u64": -2.0**63}


def test_set_refuses_an_integer_that_float64_would_round():
    with pytest.raises(StudyError) as e:
        parse_assignments(["i64=-9223372036854775809", "p=9007199254740993", "q=1e300", "r=0.1", "s=-2048"])
    assert [p.split(":")[0] for p in e.value.problems] == ["--set 'i64=-9223372036854775809'",
                                                          "--set 'p=9007199254740993'"]
    assert all("is not representable as a float64" in p for p in e.value.problems)
    assert parse_assignments(["q=1e300", "s=-9223372036854775808"]) == {"q": 1e300, "s": -2.0**63}


# 6. a binding of a type its variable lacks, and other SSD declarations the master would ignore ------
TYPED_XML = """<?xml version="1.0"?><fmiModelDescription fmiVersion="2.0" modelName="body" guid="{body}">
<CoSimulation modelIdentifier="body"/>
<TypeDefinitions><SimpleType name="Mode"><Enumeration><Item name="a" value="1"/><Item name="b" value="2"/>
</Enumeration></SimpleType></TypeDefinitions>
<ModelVariables>
<ScalarVariable name="M" valueReference="0" causality="parameter" variability="fixed"><Real start="1"/></ScalarVariable>
<ScalarVariable name="mode" valueReference="1" causality="parameter" variability="fixed"><Enumeration declaredType="Mode" start="1"/></ScalarVariable>
<ScalarVariable name="flag" valueReference="2" causality="parameter" variability="fixed"><Boolean start="false"/></ScalarVariable>
<ScalarVariable name="u" valueReference="3" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
<ScalarVariable name="y" valueReference="4" causality="output" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
</ModelVariables><ModelStructure><Outputs><Unknown index="5" dependencies=""/></Outputs></ModelStructure>
</fmiModelDescription>"""


def bound(value_xml: str, name: str = "M") -> str:
    return f'<ssv:Parameter name="{name}">{value_xml}</ssv:Parameter>'


@pytest.mark.parametrize("binding, expected", [
    (bound('<ssv:Boolean value="false"/>'), "binds M as ssv:Boolean, a type body.fmu's Real M lacks"),
    (bound('<ssv:Boolean value="true"/>', "mode"), "binds mode as ssv:Boolean, a type body.fmu's Enumeration mode"),
    (bound('<ssv:String value="5800"/>'), "parameter M is bound as ssv:String ('5800'), which cosim-opt does not set"),
    (bound('<ssv:Real value="5800"/>') + bound('<ssv:Real value="6000"/>'), "parameter M is given twice in its "
                                                                            "parameter set 'body'")])
def test_an_ssd_binding_of_a_type_its_variable_lacks_is_refused_at_load(tmp_path, binding, expected):
    fmu = fmu_of(TYPED_XML, tmp_path / "body.fmu")
    path = system_file(tmp_path / "car.ssp", [component("body", "body.fmu", binding=binding)],
                       files={"body.fmu": fmu})
    [problem] = problems_of(path)
    assert problem.startswith("car.ssp: component body") and expected in problem, problem


def test_an_ssd_binding_of_the_variables_own_kind_of_value_is_taken(tmp_path):
    fmu = fmu_of(TYPED_XML, tmp_path / "body.fmu")
    binding = (bound('<ssv:Integer value="5800"/>') + bound('<ssv:Integer value="2"/>', "mode")
               + bound('<ssv:Boolean value="true"/>', "flag"))
    system = read_system(system_file(tmp_path / "car.ssp", [component("body", "body.fmu", binding=binding)],
                                     files={"body.fmu": fmu}))
    try:
        assert system_problems(system) == []
        assert system.components["body"].bindings == {"M": 5800.0, "mode": 2.0, "flag": 1.0}
    finally:
        system.close()


def test_a_connector_of_another_kind_than_its_variable_and_a_model_exchange_component_are_refused(tmp_path):
    fmu = fmu_of(TYPED_XML, tmp_path / "body.fmu")
    path = system_file(tmp_path / "car.ssp", [component("body", "body.fmu", connectors=connector("y", "input"))],
                       files={"body.fmu": fmu})
    assert problems_of(path) == ['connector body.y is declared kind="input" in the SSD, but body.fmu declares y an '
                                 'output: a connector\'s kind must be its variable\'s causality; declare kind="output"']
    me = component("body", "body.fmu").replace('source=', 'implementation="ModelExchange" source=')
    [problem] = problems_of(system_file(tmp_path / "me.ssp", [me], files={"body.fmu": fmu}))
    assert problem.startswith('me.ssp: component body asks for implementation="ModelExchange", but the system '
                              'master co-simulates every component'), problem


def test_a_parameter_sets_boolean_for_a_variable_that_is_no_boolean_is_refused(tmp_path):
    ssv = tmp_path / "b.ssv"
    ssv.write_text('<?xml version="1.0"?><ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/'
                   'SystemStructureParameterValues" version="1.0" name="b"><ssv:Parameters>'
                   + bound('<ssv:Boolean value="true"/>', "flag") + "\n"
                   + bound('<ssv:Boolean value="true"/>', "mode") + bound('<ssv:Integer value="2"/>', "M")
                   + "</ssv:Parameters></ssv:ParameterSet>")
    variables = read_variables(describe_fmu(fmu_of(TYPED_XML, tmp_path / "body.fmu")))
    with pytest.raises(StudyError) as e:
        in_fmu_units(read_parameter_set(ssv), variables, {})
    assert e.value.problems == [f"--parameters {ssv}:2: parameter mode is ssv:Boolean, a type the FMU's Enumeration "
                                "mode lacks: give it as ssv:Real or ssv:Integer"]
    fine = ssv.read_text().replace(bound('<ssv:Boolean value="true"/>', "mode"), "")
    ssv.write_text(fine)
    assert in_fmu_units(read_parameter_set(ssv), variables, {}) == {"flag": 1.0, "M": 2.0}


# 9. an input fed twice names its feeders, the file and the line ------------------------------------
FED_TWICE = """name = "s"
[simulation]
stop_time_s = 1.0

[[inputs]]
input = "z02"
signal = "constant"
value = 0.0
rate_input = "dz01"

[[inputs]]
input = "dz02"
signal = "constant"
value = 0.0
rate_input = "ddz01"
curvature_input = "dz01"
{load_cases}
[[objectives]]
name = "J"
output = "y"
metric = "rms"
"""


def test_an_input_fed_twice_names_both_feeders_and_the_line(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(FED_TWICE.format(load_cases=""))
    with pytest.raises(StudyError) as e:
        load_study(path)
    line = path.read_text().splitlines().index('curvature_input = "dz01"') + 1
    assert e.value.problems == [f"{path} (line {line}): input 'dz01' is fed twice: by the rate_input of [[inputs]] "
                                "'z02' and by the curvature_input of [[inputs]] 'dz02'; an FMU input takes one "
                                "signal: feed it once"]


def test_an_input_a_load_case_feeds_twice_names_the_load_case_and_the_road_key(tmp_path):
    path = tmp_path / "s.toml"
    case = ('[[load_cases]]\nname = "a"\nroad = { kind = "double_bump", amplitude_m = 0.08, speed_m_s = 30.0, '
            'wheelbase_m = 2.7, front_input = "z02" }\n')
    path.write_text(FED_TWICE.format(load_cases=case).replace('curvature_input = "dz01"', 'curvature_input = "ddz02"'))
    with pytest.raises(StudyError) as e:
        load_study(path)
    assert e.value.problems == [f"{path}: load case 'a': input 'z02' is fed twice: by [road] front_input and by "
                                "[[inputs]] 'z02'; an FMU input takes one signal: feed it once"]


# 10. a name clash cites the entry it asks to rename -------------------------------------------------
CLASH = """name = "s"
[simulation]
stop_time_s = 1.0

[[design_variables]]
parameter = "k"
low = 1.0
high = 2.0

[[design_variables]]
parameter = "k"
low = 1.0
high = 3.0

[[objectives]]
name = "J1"
output = "y"
metric = "rms"

[[constraints]]
name = "J1"
expression = "J1 +"
upper = 1.0
"""


def test_a_name_clash_and_an_entrys_problem_cite_the_entry_they_are_about():
    lines = CLASH.splitlines()
    second_k = [n for n, t in enumerate(lines, 1) if t == 'parameter = "k"'][-1]
    constraint = [n for n, t in enumerate(lines, 1) if t == 'name = "J1"'][-1]
    expression = lines.index('expression = "J1 +"') + 1
    with pytest.raises(StudyError) as e:
        study_from_dict(tomllib.loads(CLASH), source="s.toml", text=CLASH)
    by_line = {p.split(")")[0]: p for p in e.value.problems}
    assert "rename the constraint" in by_line[f"s.toml (line {constraint}"]
    assert "design variable 'k' appears more than once" in by_line[f"s.toml (line {second_k}"]
    assert by_line[f"s.toml (line {expression}"].startswith(f"s.toml (line {expression}): constraint J1: ")


# a step at the stop time is never seen -----------------------------------------------------------
@pytest.mark.parametrize("time_s, warned", [(1.0, True), (1.5, True), (0.99, False)])
def test_a_step_at_the_stop_time_is_warned_of_as_one_after_it(time_s, warned):
    study = dataclasses.replace(paper_study(), road=None, simulation=Simulation(stop_time_s=1.0, step_s=0.01),
                                inputs=(Input("u", "step", before=0.0, after=1.0, time_s=time_s),))
    expected = [f"warning: input 'u' (step): time_s = {time_s:g} is {'at' if time_s == 1.0 else 'after'} "
                "stop_time_s = 1: the FMU only ever sees before = 0"]
    assert signal_warnings(study) == (expected if warned else [])


# a system run's moved or changed system is worded for a system ---------------------------------
@pytest.mark.parametrize("suffix, what", [(".ssp", "system"), (".ssd", "system"), (".fmu", "FMU")])
def test_a_moved_or_changed_system_is_named_a_system_on_resume_and_report(tmp_path, suffix, what):
    from cosim_opt.campaigns.meta import RunMeta
    from cosim_opt.campaigns.rundir import _checked_inputs
    from cosim_opt.errors import CosimOptError

    model = tmp_path / f"car{suffix}"
    meta = RunMeta(fmu=str(model), fmu_sha256="0" * 64)
    with pytest.raises(CosimOptError) as gone:
        _checked_inputs(meta, paper_study(), None)
    model.write_bytes(b"another")
    with pytest.raises(CosimOptError) as changed:
        _checked_inputs(meta, paper_study(), None)
    given = ".ssp or .ssd (--fmu takes the run's system too)" if what == "system" else "FMU"
    assert str(gone.value) == f"the run's {what} {model} is gone: pass --fmu with the same {given}"
    assert str(changed.value).startswith(f"{model} is not the {what} this run used")
    assert str(changed.value).endswith(f"pass --fmu with the original {given}")
