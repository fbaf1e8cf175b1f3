"""SSP 1.0 parameter sets (.ssv) read for `simulate --parameters`: every Real value with its
unit (Integer and Boolean ones as numbers, a boolean 0 or 1), converted to the unit the FMU declares for the parameter, or refused with the reason.

A unit is what SSP (ssc:Unit) and FMI (UnitDefinitions) both say of it (fmi/units.py); the
definitions come from the parameter set's own Units, else the FMU's UnitDefinitions.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cosim_opt.errors import StudyError
from cosim_opt.fmi import ssp_schema
from cosim_opt.fmi.runner import Variable
from cosim_opt.fmi.units import SSC, Unit, unit_of

__all__ = ["ParameterSet", "ParameterValue", "in_fmu_units", "read_parameter_set"]

SSV = "{http://ssp-standard.org/SSP1/SystemStructureParameterValues}"
VALUE_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")


@dataclass(frozen=True)
class ParameterValue:
    value: float
    unit: str | None
    line: int
    type: str = "Real"  # its ssv element: Real, Integer or Boolean


@dataclass(frozen=True)
class ParameterSet:
    """A parameter set's Real values by parameter name, and the units it defines."""

    path: str
    values: dict[str, ParameterValue]
    units: dict[str, Unit] = field(default_factory=dict)


def read_parameter_set(path: str | Path) -> ParameterSet:
    """An SSV file validated against the SSP schema that FMPy ships, its Real parameters and
    units; a parameter given twice, a value that is no finite number, a type other than Real,
    or a TOML file instead of an SSV is refused, every problem at once."""
    from lxml import etree  # type: ignore[import-untyped]  # fmpy's XML library, without stubs

    where = f"--parameters {path}"
    try:
        text = Path(path).read_bytes()
    except OSError as e:
        raise StudyError([f"{where}: cannot read it: {e.strerror or e}"]) from None
    if _is_toml(Path(path), text):
        raise StudyError([f"{where} is TOML; --parameters takes an SSP parameter set (.ssv); put TOML values "
                          "in the study's [fixed_parameters], or give them as --set name=value"])
    try:
        root = etree.fromstring(text)
        ssp_schema.validate(root, "SystemStructureParameterValues.xsd")
    except Exception as e:  # the XML parser's or the schema's own complaint
        raise StudyError([f"{where}: not a valid SSP parameter set: {' '.join(str(e).split())}"]) from None
    problems: list[str] = []
    values: dict[str, ParameterValue] = {}
    for parameter in root.iter(f"{SSV}Parameter"):
        name, line = parameter.get("name"), parameter.sourceline
        entry = next((child for child in parameter if child.tag.startswith(SSV)), None)
        kind = "" if entry is None else entry.tag[len(SSV):]
        if name in values:
            problems.append(f"{where}:{line}: parameter {name} is given a second time (first at line "
                            f"{values[name].line}): give each parameter once")
        elif entry is None or kind not in ("Real", "Integer", "Boolean"):
            problems.append(f"{where}:{line}: parameter {name} is {kind or 'without a value'}, only Real, Integer "
                            "and Boolean are supported")
        elif kind == "Boolean":  # xs:boolean: true, false, 1 or 0
            values[name] = ParameterValue(float(entry.get("value") in ("true", "1")), None, line, kind)
        elif not math.isfinite(value := float(entry.get("value"))):
            problems.append(f"{where}:{line}: parameter {name} = {value} must be a finite number")
        else:
            values[name] = ParameterValue(value, entry.get("unit"), line, kind)
    units = {u.get("name"): unit_of(u, u.get("name")) for u in root.iterfind(f"{SSV}Units/{SSC}Unit")}
    if problems:
        raise StudyError(problems)
    return ParameterSet(str(path), values, units)


def _is_toml(path: Path, text: bytes) -> bool:
    """A .toml file, or one that is no XML and reads as TOML (a study's [fixed_parameters])."""
    import tomllib

    if path.suffix.lower() == ".toml":
        return True
    if text.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(b"<"):
        return False
    try:
        return bool(tomllib.loads(text.decode("utf-8")))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False


def in_fmu_units(parameter_set: ParameterSet, variables: Mapping[str, Variable],
                 units: Mapping[str, Unit]) -> dict[str, float]:
    """The set's values in the units the FMU declares for its parameters (`units`: the FMU's
    UnitDefinitions); a value whose unit does not convert, or an ssv:Boolean for a variable that
    is no Boolean, is refused. A name the FMU does not have passes through as it is, for the
    caller to report with the FMU's names."""
    problems: list[str] = []
    converted: dict[str, float] = {}
    for name, given in parameter_set.values.items():
        variable = variables.get(name)
        target = None if variable is None else variable.unit
        if variable is not None and given.type == "Boolean" and variable.type != "Boolean":  # a number may be 0 or 1
            problems.append(f"--parameters {parameter_set.path}:{given.line}: parameter {name} is ssv:Boolean, a type "
                            f"the FMU's {variable.type} {name} lacks: give it as ssv:Real or ssv:Integer")
            continue
        if variable is None or given.unit is None or given.unit == target:
            converted[name] = given.value
            continue
        where = f"--parameters {parameter_set.path}:{given.line}: parameter {name}"
        if not target:
            problems.append(f"{where} is given in {given.unit!r}, but the FMU declares no unit for it: "
                            "give the value in the FMU's own terms, without a unit")
            continue
        source_unit = parameter_set.units.get(given.unit) or units.get(given.unit)
        target_unit = units.get(target) or parameter_set.units.get(target)
        missing = [u for u, d in ((given.unit, source_unit), (target, target_unit)) if d is None]
        if missing:
            problems.append(f"{where}: no definition of the unit {missing[0]!r} in the parameter set's Units or "
                            f"the FMU's UnitDefinitions, so {given.unit!r} cannot be converted to the FMU's "
                            f"{target!r}: give the value in {target!r}")
            continue
        assert source_unit is not None and target_unit is not None
        if source_unit.exponents != target_unit.exponents:
            problems.append(f"{where} is given in {given.unit!r}, which is not a unit of the same quantity as "
                            f"the FMU's {target!r}: give the value in {target!r}")
            continue
        si = source_unit.factor * given.value + source_unit.offset
        converted[name] = (si - target_unit.offset) / target_unit.factor
    if problems:
        raise StudyError(problems)
    return converted
