"""SSP parameter sets for `simulate --parameters`: each parameter once, values converted to the
FMU's units by the SI definitions of both units (or refused), TOML pointed to its place."""
from __future__ import annotations

import json

import pytest

from cosim_opt.cli import main
from cosim_opt.errors import StudyError
from cosim_opt.fmi.runner import Variable
from cosim_opt.fmi.units import Unit
from cosim_opt.problem.parameter_sets import in_fmu_units, read_parameter_set

HEAD = ('<?xml version="1.0" encoding="UTF-8"?>\n'
        '<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
        'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0" name="t">\n')


def ssv(tmp_path, parameters: str, units: str = "", name: str = "p.ssv"):
    path = tmp_path / name
    path.write_text(HEAD + f"<ssv:Parameters>\n{parameters}</ssv:Parameters>\n"
                    + (f"<ssv:Units>{units}</ssv:Units>\n" if units else "") + "</ssv:ParameterSet>\n")
    return path


def real(name: str, value: str, unit: str | None = None) -> str:
    unit_attribute = f' unit="{unit}"' if unit else ""
    return f'<ssv:Parameter name="{name}"><ssv:Real value="{value}"{unit_attribute}/></ssv:Parameter>\n'


def parameter(name: str, unit: str | None) -> Variable:
    return Variable(name, 0, "parameter", "tunable", "Real", unit, "0", None, None, None)


# SI definitions written out by hand: 1 kN/m = 1000 kg s^-2, 1 mm = 0.001 m, degC = K + 273.15
KN_PER_M = '<ssc:Unit name="kN/m"><ssc:BaseUnit kg="1" s="-2" factor="1000"/></ssc:Unit>'
MM = '<ssc:Unit name="mm"><ssc:BaseUnit m="1" factor="0.001"/></ssc:Unit>'
FMU_UNITS = {"N/m": Unit((1, 0, -2, 0, 0, 0, 0, 0)), "m": Unit((0, 1, 0, 0, 0, 0, 0, 0)),
             "K": Unit((0, 0, 0, 0, 1, 0, 0, 0)), "degC": Unit((0, 0, 0, 0, 1, 0, 0, 0), 1.0, 273.15)}
VARIABLES = {"kf1": parameter("kf1", "N/m"), "zc_0": parameter("zc_0", "m"), "n": parameter("n", None),
             "T": parameter("T", "K")}


def test_a_parameter_given_twice_is_refused_naming_both_lines(tmp_path):
    path = ssv(tmp_path, real("kf1", "1000") + real("bf", "1") + real("kf1", "2000"))
    with pytest.raises(StudyError) as e:
        read_parameter_set(path)
    assert "parameter kf1 is given a second time (first at line 4)" in str(e.value)
    assert f"{path}:6:" in str(e.value)


def test_values_in_another_unit_are_converted_by_the_si_definitions(tmp_path):
    path = ssv(tmp_path, real("kf1", "12.5", "kN/m") + real("zc_0", "20", "mm") + real("T", "25", "degC")
               + real("n", "3"), KN_PER_M + MM)
    values = in_fmu_units(read_parameter_set(path), VARIABLES, FMU_UNITS)
    assert values == pytest.approx({"kf1": 12500.0, "zc_0": 0.02, "T": 298.15, "n": 3.0}, rel=1e-12)


def test_a_unit_of_another_quantity_or_without_a_definition_is_refused(tmp_path):
    path = ssv(tmp_path, real("kf1", "12.5", "mm") + real("zc_0", "1", "ft") + real("n", "2", "mm"), MM)
    with pytest.raises(StudyError) as e:
        in_fmu_units(read_parameter_set(path), VARIABLES, FMU_UNITS)
    problems = e.value.problems
    assert len(problems) == 3
    assert "kf1 is given in 'mm', which is not a unit of the same quantity as the FMU's 'N/m'" in problems[0]
    assert "no definition of the unit 'ft'" in problems[1]
    assert "n is given in 'mm', but the FMU declares no unit for it" in problems[2]


def test_the_units_own_name_needs_no_definition(tmp_path):
    path = ssv(tmp_path, real("kf1", "12.5", "N/m"))
    assert in_fmu_units(read_parameter_set(path), VARIABLES, {}) == {"kf1": 12.5}


def test_a_toml_file_is_pointed_to_the_studys_fixed_parameters(tmp_path):
    for name in ("d.toml", "d.txt"):
        (tmp_path / name).write_text("[fixed_parameters]\nkf1 = 1000.0\n")
        with pytest.raises(StudyError) as e:
            read_parameter_set(tmp_path / name)
        message = str(e.value)
        assert "is TOML; --parameters takes an SSP parameter set (.ssv)" in message
        assert "[fixed_parameters]" in message and "XML" not in message and "line 1, column" not in message


def test_a_value_that_is_no_finite_number_is_refused(tmp_path):
    with pytest.raises(StudyError) as e:
        read_parameter_set(ssv(tmp_path, real("kf1", "INF")))
    assert "parameter kf1 = inf must be a finite number" in str(e.value)


@pytest.mark.slow
def test_simulate_converts_a_parameter_set_to_the_fmus_units(halfcar_fmu, tmp_path, capsys):
    path = ssv(tmp_path, real("kf1", "12.5", "kN/m") + real("zc_0", "5", "mm"), KN_PER_M + MM)
    assert main(["simulate", "--fmu", str(halfcar_fmu), "--parameters", str(path), "--json",
                 "--out", str(tmp_path / "a")]) == 0
    converted = json.loads(capsys.readouterr().out)
    assert main(["simulate", "--fmu", str(halfcar_fmu), "--set", "kf1=12500", "--set", "zc_0=0.005", "--json",
                 "--out", str(tmp_path / "b")]) == 0
    assert converted == json.loads(capsys.readouterr().out)
    (tmp_path / "fixed.toml").write_text("[fixed_parameters]\nkf1 = 1000.0\n")
    assert main(["simulate", "--fmu", str(halfcar_fmu), "--parameters", str(tmp_path / "fixed.toml"),
                 "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "is TOML; --parameters takes an SSP parameter set" in err and "Traceback" not in err
