"""Units as SSP (ssc:Unit) and FMI (UnitDefinitions) both define them: the exponents of the SI
base units and value_in_SI = factor * value + offset. Two units convert into each other when
their exponents agree; a parameter set's values (problem/parameter_sets.py) and a system's
connections (fmi/system_connectors.py) are converted by them."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from cosim_opt.errors import StudyError

SSC = "{http://ssp-standard.org/SSP1/SystemStructureCommon}"
BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


@dataclass(frozen=True)
class Unit:
    """A unit by its SI base-unit exponents (in BASE_UNITS' order): SI = factor * value + offset."""

    exponents: tuple[int, ...]
    factor: float = 1.0
    offset: float = 0.0


def unit_of(element: Any, name: str) -> Unit:
    """The Unit of an ssc:Unit or FMI Unit element (its BaseUnit child; none: dimensionless)."""
    base = next((child for child in element if child.tag in (f"{SSC}BaseUnit", "BaseUnit")), None)
    attributes = {} if base is None else base.attrib
    try:
        return Unit(tuple(int(attributes.get(b, 0)) for b in BASE_UNITS),
                    float(attributes.get("factor", 1.0)), float(attributes.get("offset", 0.0)))
    except ValueError:
        raise StudyError([f"unit {name!r}: its BaseUnit holds a value that is not a number: "
                          f"{dict(attributes)}"]) from None


def fmu_units(model_description: Any) -> dict[str, Unit]:
    """The FMU's UnitDefinitions (fmpy's model description) by unit name; a unit without a
    BaseUnit says nothing of its relation to SI, so it is left out (None, a system: none)."""
    if model_description is None:
        return {}
    return {unit.name: Unit(tuple(int(getattr(unit.baseUnit, b)) for b in BASE_UNITS),
                            float(unit.baseUnit.factor), float(unit.baseUnit.offset))
            for unit in model_description.unitDefinitions or [] if unit.baseUnit is not None}


def conversion(source: Unit, target: Unit) -> tuple[float, float]:
    """(gain, offset) with value_in_target = gain * value_in_source + offset, through SI; the
    units must measure the same quantity (equal exponents)."""
    gain = source.factor / target.factor
    return gain, (source.offset - target.offset) / target.factor
