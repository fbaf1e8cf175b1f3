"""Hard edges, round 5 (issue 29): declared bounds that FMPy does not hand over (an FMI 3
unsigned integer's, a declared type's), integers that float64 cannot hold, bindings of a type
the variable lacks, and messages that name the entry and line they are about."""
from __future__ import annotations

import dataclasses
import zipfile
from pathlib import Path

import pytest

from cosim_opt.fmi.model import describe_fmu, read_variables
from cosim_opt.problem.fmu_checks import fmu_problems, override_problems
from cosim_opt.problem.study import DesignVariable, paper_study


def fmu_of(xml: str, path: Path) -> Path:
    """An FMU holding only its model description: enough to read its variables, no build."""
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("modelDescription.xml", xml)
    return path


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
