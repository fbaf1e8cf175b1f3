"""The nonlinear 4-DOF half car (SPEC section 1) as a PythonFMU co-simulation slave.

The road arrives only through the inputs z01/z02 (heights under the tyres), dz01/dz02
(their slopes) and ddz01/ddz02 (their curvatures) at the start of the coming communication
step: the FMU integrates the road as that quadratic across the step, exactly (PythonFMU
cannot receive FMI input derivatives). Curvatures of 0 make it a ramp, slopes of 0 a hold.
"""
from __future__ import annotations

from math import isfinite
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

from halfcar_dynamics import OUTPUT_NAMES, HalfCarIntegrator

# name -> (start, unit, description); paper Table-1, the reference design
PARAMETERS = {
    "M": (580.0, "kg", "sprung mass"),
    "I": (910.0, "kg.m2", "pitch inertia of the sprung mass"),
    "mf": (40.0, "kg", "front unsprung mass"),
    "mr": (30.0, "kg", "rear unsprung mass"),
    "a": (1.25, "m", "distance from the centre of gravity to the front axle"),
    "b": (1.45, "m", "distance from the centre of gravity to the rear axle"),
    "kf1": (10000.0, "N/m", "front suspension stiffness"),
    "kr1": (10000.0, "N/m", "rear suspension stiffness"),
    "bf": (1000.0, "N.s/m", "front suspension damping"),
    "br": (1000.0, "N.s/m", "rear suspension damping"),
    "kf2": (100000.0, "N/m", "front tyre stiffness"),
    "kr2": (100000.0, "N/m", "rear tyre stiffness"),
}
DAMPINGS = {"bf", "br"}  # may be zero; every other parameter must be positive

INITIAL_STATE = {
    "zc_0": (0.0, "m", "initial body heave (0: static equilibrium)"),
    "theta_0": (0.0, "rad", "initial body pitch, positive front up"),
    "z1_0": (0.0, "m", "initial front unsprung mass displacement"),
    "z2_0": (0.0, "m", "initial rear unsprung mass displacement"),
}

FIXED = {"g": (9.80665, "m/s2", "gravitational acceleration, for the static tyre loads")}

INPUTS = {
    "z01": ("m", "road height under the front tyre"),
    "z02": ("m", "road height under the rear tyre"),
    "dz01": ("m/s", "slope of z01 at the start of the coming communication step (0 holds z01)"),
    "dz02": ("m/s", "slope of z02 at the start of the coming communication step (0 holds z02)"),
    "ddz01": ("m/s2", "curvature (second derivative) of z01 across the coming communication step (0: a ramp)"),
    "ddz02": ("m/s2", "curvature (second derivative) of z02 across the coming communication step (0: a ramp)"),
}

OUTPUTS = {
    "acc_front": ("m/s2", "front body acceleration zc'' + a th''"),
    "acc_rear": ("m/s2", "rear body acceleration zc'' - b th''"),
    "defl_front": ("m", "front suspension deflection z1 - zc - a sin th"),
    "defl_rear": ("m", "rear suspension deflection z2 - zc + b sin th"),
    "tyre_defl_front": ("m", "front tyre deflection z1 - z01"),
    "tyre_defl_rear": ("m", "rear tyre deflection z2 - z02"),
    "zc": ("m", "body heave at the centre of gravity"),
    "theta": ("rad", "body pitch, positive front up"),
    "z1": ("m", "front unsprung mass displacement"),
    "z2": ("m", "rear unsprung mass displacement"),
    "zc_dot": ("m/s", "body heave velocity"),
    "theta_dot": ("rad/s", "body pitch rate"),
    "z1_dot": ("m/s", "front unsprung mass velocity"),
    "z2_dot": ("m/s", "rear unsprung mass velocity"),
    "tyre_load_front": ("N", "front tyre load g (M b/(a+b) + mf) + kf2 (z01 - z1); below 0 the tyre is off the road"),
    "tyre_load_rear": ("N", "rear tyre load g (M a/(a+b) + mr) + kr2 (z02 - z2); below 0 the tyre is off the road"),
}

if tuple(OUTPUTS) != OUTPUT_NAMES:
    raise ImportError("halfcar.OUTPUTS and halfcar_dynamics.OUTPUT_NAMES disagree")

# SI base-unit exponents of every unit used above
UNITS = {
    "m": {"m": 1},
    "rad": {"rad": 1},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "m/s": {"m": 1, "s": -1},
    "rad/s": {"rad": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
}

EXPERIMENT = DefaultExperiment(start_time=0.0, stop_time=4.5, step_size=0.01)


def add_units_and_structure(root: Element, units_by_name: dict[str, str]) -> None:
    """Give the model description what PythonFMU leaves out: units, their
    definitions, the physical parameters' lower bound 0 (so that an importer can refuse
    a negative value before it simulates) and the initial unknowns that FMI 2.0
    requires for outputs."""
    variables = root.find("ModelVariables")
    for sv in variables:
        unit = units_by_name.get(sv.get("name"))
        if unit is not None:
            sv.find("Real").set("unit", unit)
        if sv.get("name") in PARAMETERS:
            sv.find("Real").set("min", "0.0")
    definitions = Element("UnitDefinitions")
    for name in sorted(set(units_by_name.values())):
        unit = SubElement(definitions, "Unit", name=name)
        SubElement(unit, "BaseUnit", {k: str(v) for k, v in UNITS[name].items()})
    # FMI 2.0 order: CoSimulation, UnitDefinitions, ..., ModelVariables, ModelStructure
    root.insert(list(root).index(root.find("CoSimulation")) + 1, definitions)
    structure = root.find("ModelStructure")
    outputs = structure.find("Outputs")
    if outputs is not None:
        initial = SubElement(structure, "InitialUnknowns")
        for unknown in outputs:
            SubElement(initial, "Unknown", index=unknown.get("index"))


def register_interface(slave: Fmi2Slave, on_parameter=None) -> dict[str, str]:
    """Give slave the half car's variables at their start values and register them;
    returns variable name -> unit."""
    for name, (start, _, _) in {**PARAMETERS, **INITIAL_STATE, **FIXED}.items():
        setattr(slave, name, start)
    for name in INPUTS:
        setattr(slave, name, 0.0)
    slave.outputs = [0.0] * len(OUTPUTS)
    units = {}
    for name, (_, unit, description) in PARAMETERS.items():
        setter = None if on_parameter is None else (lambda v, n=name: on_parameter(n, v))
        slave.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                     variability=Fmi2Variability.tunable,
                                     description=description, setter=setter))
        units[name] = unit
    for name, (_, unit, description) in {**INITIAL_STATE, **FIXED}.items():
        setter = None if on_parameter is None else (lambda v, n=name: on_parameter(n, v))
        slave.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                     variability=Fmi2Variability.fixed,
                                     description=description, setter=setter))
        units[name] = unit
    for name, (unit, description) in INPUTS.items():
        slave.register_variable(Real(name, causality=Fmi2Causality.input, description=description))
        units[name] = unit
    for index, (name, (unit, description)) in enumerate(OUTPUTS.items()):
        # outputs live in one list that each step replaces: a single assignment publishes them
        slave.register_variable(Real(name, causality=Fmi2Causality.output, description=description,
                                     getter=lambda i=index: slave.outputs[i]))
        units[name] = unit
    return units


def parameter_problem(name: str, value: float) -> str | None:
    """Why value is not acceptable for parameter name, or None."""
    if not isfinite(value):
        return f"parameter {name} = {value!r} is not a finite number"
    if name in PARAMETERS:
        unit = PARAMETERS[name][1]
        if name in DAMPINGS and value < 0:
            return f"parameter {name} = {value!r} {unit}: a damping must be >= 0"
        if name not in DAMPINGS and value <= 0:
            return f"parameter {name} = {value!r} {unit}: must be > 0"
    return None


class HalfCar(Fmi2Slave):
    """Nonlinear passive half car over a road given by its inputs.

    Refusals never raise: PythonFMU turns a Python exception into fmi2Fatal and then
    frees the slave's Python objects, so a host that goes on to call fmi2Terminate
    crashes. Instead a refused value is logged at once (status error, naming the
    variable and its value), the outputs become NaN and every fmi2DoStep returns
    fmi2Discard until the value is corrected or the instance is reset.
    """

    author = "cosim-opt"
    description = "Nonlinear 4-DOF passive half car (heave, pitch, two wheel hops)"
    default_experiment = EXPERIMENT

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._units = register_interface(self, on_parameter=self._set_parameter)
        self._output_position = {vr: OUTPUT_NAMES.index(v.name) for vr, v in self.vars.items() if v.name in OUTPUTS}
        self._problems: dict[str, str] = {}  # parameter name -> why its value is refused
        self._integrator = None  # built at initialisation, rebuilt when a parameter changes

    def to_xml(self, model_options=dict()):
        root = super().to_xml(model_options)
        add_units_and_structure(root, self._units)
        return root

    def get_real(self, vrs):
        # the host reads the outputs after every step: straight from the list the step published
        # (the same floats as the registered getters give); anything else the usual way
        try:
            outputs, position = self.outputs, self._output_position
            return [outputs[position[vr]] for vr in vrs]
        except KeyError:
            return super().get_real(vrs)

    def _error(self, message: str) -> None:
        self.log(message, Fmi2Status.error)

    def _set_parameter(self, name: str, value: float) -> None:
        setattr(self, name, value)
        problem = parameter_problem(name, value)
        if problem is not None:
            self._problems[name] = problem
            self._error(f"{problem}; the FMU will not step until it is corrected")
            self._integrator = None
            self.outputs = [float("nan")] * len(OUTPUTS)
            return
        self._problems.pop(name, None)
        if name in PARAMETERS and self._integrator is not None:
            self._integrator = self._build_integrator(keep_state=True)

    def _build_integrator(self, keep_state: bool) -> HalfCarIntegrator:
        integrator = HalfCarIntegrator({name: getattr(self, name) for name in (*PARAMETERS, *FIXED)})
        if keep_state:
            x = self._integrator.x
        else:
            x = [self.zc_0, self.theta_0, self.z1_0, self.z2_0, 0.0, 0.0, 0.0, 0.0]
        integrator.set_state(x, self.z01, self.z02)
        return integrator

    def exit_initialization_mode(self):
        if self._ready():
            self.outputs = self._integrator.outputs

    def _ready(self) -> bool:
        """Can the model step? Logs every reason why not (the cold path)."""
        for problem in self._problems.values():
            self._error(f"{problem}; refusing to step")
        bad_inputs = [name for name in INPUTS if not isfinite(getattr(self, name))]
        for name in bad_inputs:
            self._error(f"input {name} = {getattr(self, name)!r} is not a finite number; refusing to step")
        if self._problems or bad_inputs:
            self.outputs = [float("nan")] * len(OUTPUTS)
            return False
        if self._integrator is None:
            self._integrator = self._build_integrator(keep_state=False)
        return True

    def do_step(self, current_time: float, step_size: float) -> bool:
        z01, z02, dz01, dz02, ddz01, ddz02 = self.z01, self.z02, self.dz01, self.dz02, self.ddz01, self.ddz02
        # one test on the hot path for all that could be wrong
        if self._integrator is None or not isfinite(z01 + z02 + dz01 + dz02 + ddz01 + ddz02):
            if not self._ready():
                return False
        if not step_size >= 0:
            self._error(f"communication step {step_size!r} s must be >= 0")
            return False
        self._integrator.advance(step_size, z01, z02, dz01, dz02, ddz01, ddz02)
        self.outputs = outputs = self._integrator.outputs
        if not isfinite(outputs[0]):  # every state feeds acc_front: one test catches them all
            self._error(f"the state became non-finite at t = {current_time + step_size} s")
            return False
        return True
