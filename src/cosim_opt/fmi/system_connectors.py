"""What an SSD declares of its connectors and connections beyond what fmpy's reader keeps: a
connector's type and unit, the SSD's unit definitions (ssd:Units), a connection's
transformation and suppressUnitConversion; and what they mean for the master.

A connector's type must be its FMU variable's (SSP 1.0: "if the type of the connector differs
from the type of the underlying FMU variable this constitutes an error"). The unit of a
connection's end is its FMU variable's, or, where the FMU declares none, its connector's; two
ends in different units convert into each other when both units are defined (in the SSD's
Units, else the end's FMU's UnitDefinitions) and measure the same quantity: the consumer then
gets gain * value + offset (and its input derivatives times gain), as SSP's "automatic unit
conversions" ask. Anything else is refused, before anything runs.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from xml.etree import ElementTree

from cosim_opt.fmi.model import Variable
from cosim_opt.fmi.units import SSC, Unit, conversion, unit_of

SSD = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"
# an SSP connector type -> the FMI 2 and FMI 3 variable types it describes
CONNECTOR_TYPES = {
    "Real": ("Real", "Float64", "Float32"),
    "Integer": ("Integer", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64"),
    "Boolean": ("Boolean",), "String": ("String",), "Enumeration": ("Enumeration",), "Binary": ("Binary",),
}
# an SSP connector kind -> the FMU causalities it may stand for (inout, SSP's own, is not checked)
CAUSALITIES = {"input": ("input",), "output": ("output", "local"), "parameter": ("parameter",),
               "calculatedParameter": ("calculatedParameter",)}
TRANSFORMATIONS = ("LinearTransformation", "BooleanMappingTransformation", "IntegerMappingTransformation",
                   "EnumerationMappingTransformation")
IDENTITY = (1.0, 0.0)


@dataclass(frozen=True)
class Connector:
    """A component's connector as the SSD declares it (type and unit: None where not given)."""

    type: str | None = None
    unit: str | None = None
    kind: str | None = None  # input, output, parameter, calculatedParameter, inout


@dataclass(frozen=True)
class ConnectionDeclaration:
    suppress_unit_conversion: bool = False
    transformation: str | None = None  # the element's name, e.g. 'LinearTransformation'


@dataclass(frozen=True)
class Declarations:
    """The SSD's unit definitions, each component's connectors by name (the first component of
    a name), and each connection's declaration, in the document's order."""

    units: dict[str, Unit] = field(default_factory=dict)
    connectors: dict[str, dict[str, Connector]] = field(default_factory=dict)
    connections: list[ConnectionDeclaration] = field(default_factory=list)
    implementations: dict[str, str] = field(default_factory=dict)  # a component's, where it names one


def read_declarations(ssd: bytes) -> Declarations:
    """What an SSD (already validated against the SSP schema) declares of connectors and
    connections: the document's own units, every component's connector kinds, types and units,
    and the implementation a component asks for."""
    root = ElementTree.fromstring(ssd)
    units = {u.get("name", ""): unit_of(u, u.get("name", "")) for u in root.iterfind(f"{SSD}Units/{SSC}Unit")}
    system = root.find(f"{SSD}System")
    connectors: dict[str, dict[str, Connector]] = {}
    connections: list[ConnectionDeclaration] = []
    implementations: dict[str, str] = {}
    if system is not None:
        for component in system.iterfind(f"{SSD}Elements/{SSD}Component"):
            if component.get("implementation") is not None:  # FMPy's reader drops it
                implementations.setdefault(component.get("name", ""), component.get("implementation", ""))
            own: dict[str, Connector] = {}
            for c in component.iterfind(f"{SSD}Connectors/{SSD}Connector"):
                kind = next((child for child in c if child.tag.startswith(SSC)), None)
                own[c.get("name", "")] = Connector(None if kind is None else kind.tag[len(SSC):],
                                                   None if kind is None else kind.get("unit"), c.get("kind"))
            connectors.setdefault(component.get("name", ""), own)
        for c in system.iterfind(f"{SSD}Connections/{SSD}Connection"):
            common = [child.tag[len(SSC):] for child in c if child.tag.startswith(SSC)]
            transformation = next((t for t in common if t in TRANSFORMATIONS), None)
            connections.append(ConnectionDeclaration(c.get("suppressUnitConversion") in ("true", "1"),
                                                     transformation))
    return Declarations(units, connectors, connections, implementations)


def connector_problems(component: str, connectors: dict[str, Connector], variables: dict[str, Variable],
                       fmu_name: str) -> list[str]:
    """A connector whose kind is not its FMU variable's causality, whose type is not its
    variable's, or whose unit contradicts the one the FMU declares for it."""
    problems = []
    for name, connector in connectors.items():
        v = variables.get(name)
        if v is None:
            continue
        if v.causality not in CAUSALITIES.get(connector.kind or "", (v.causality,)):
            problems.append(f"connector {component}.{name} is declared kind=\"{connector.kind}\" in the SSD, but "
                            f"{fmu_name} declares {name} a{'n' if v.causality[0] in 'aeiou' else ''} {v.causality}: "
                            "a connector's kind must be its variable's causality"
                            + (f"; declare kind=\"{v.causality}\"" if v.causality in CAUSALITIES else ""))
        elif connector.type is not None and v.type not in CONNECTOR_TYPES.get(connector.type, ()):
            problems.append(f"connector {component}.{name} is declared ssc:{connector.type} in the SSD, but "
                            f"{fmu_name} declares {name} {v.type}: a connector's type must be its variable's; "
                            f"declare it ssc:{_connector_type(v.type)}")
        elif connector.unit and v.unit and connector.unit != v.unit:
            problems.append(f"connector {component}.{name} is declared in {connector.unit!r} in the SSD, but "
                            f"{fmu_name} declares {name} in {v.unit!r}: a connector's unit must be its variable's; "
                            f"declare {v.unit!r} (a connection between two units converts)")
    return problems


def _connector_type(fmi_type: str) -> str:
    return next((kind for kind, fmi in CONNECTOR_TYPES.items() if fmi_type in fmi), fmi_type)


def end_unit(connector: Connector | None, variable: Variable) -> str | None:
    """The unit a connection's end is in: its FMU variable's, else its connector's."""
    return variable.unit or (connector.unit if connector is not None else None) or None


def unit_conversion(given: str, target: str, ssd_units: dict[str, Unit], given_fmu_units: dict[str, Unit],
                    target_fmu_units: dict[str, Unit]) -> tuple[float, float] | str:
    """(gain, offset) with value_in_target = gain * value_in_given + offset, each unit defined
    in the SSD's Units, else its FMU's UnitDefinitions; or why the two do not convert."""
    source = ssd_units.get(given) or given_fmu_units.get(given)
    goal = ssd_units.get(target) or target_fmu_units.get(target)
    missing = [u for u, d in ((given, source), (target, goal)) if d is None]
    if missing:
        return f"the unit {missing[0]!r} is defined neither in the SSD's Units nor in its FMU's UnitDefinitions"
    assert source is not None and goal is not None
    if source.exponents != goal.exponents:
        return f"{given!r} and {target!r} measure different quantities (their SI base units differ)"
    return conversion(source, goal)


End = tuple[str, str | None, dict[str, Unit]]  # component.variable, its unit, its FMU's unit definitions


def connection_conversion(label: str, ends: tuple[End, End], ssd_units: dict[str, Unit],
                          suppress_unit_conversion: bool) -> tuple[float, float] | str:
    """(gain, offset) that a connection's consumer gets its source's value through, or the
    problem why its ends' units do not convert. An end without a unit is taken as it is."""
    (start, start_unit, start_fmu_units), (end, end_unit_, end_fmu_units) = ends
    if suppress_unit_conversion or start_unit is None or end_unit_ is None or start_unit == end_unit_:
        return IDENTITY
    converted = unit_conversion(start_unit, end_unit_, ssd_units, start_fmu_units, end_fmu_units)
    if isinstance(converted, str):
        return (f"{label}: {start} is in {start_unit!r} and {end} in {end_unit_!r}, and {converted}: define the "
                "units in ssd:Units (their ssc:BaseUnit) and connect an output to an input of the same quantity, "
                "or set suppressUnitConversion=\"true\" on the connection to pass the values as they are")
    return converted
