"""The linear 7-DOF full car (SPEC section 10) as a PythonFMU co-simulation slave.

Axes and signs are in fullcar_dynamics' docstring: heave up, pitch front up, roll left side
up, corner attachment heights z + l_i th + y_i phi (l = +a front, -b rear; y = +t/2 left,
-t/2 right). Corners: fl front-left, fr front-right, rl rear-left, rr rear-right.

As in the half car, the road arrives only through inputs at the start of the coming
communication step: heights zr_*, slopes dzr_* and curvatures ddzr_*; the FMU integrates
the road as that quadratic across the step, exactly (PythonFMU cannot receive FMI input
derivatives). Curvatures of 0 make it a ramp, slopes of 0 a hold.
"""
from __future__ import annotations

from math import isfinite
from typing import Any, Callable
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import (  # type: ignore[import-untyped]
    DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real)
from pythonfmu.enums import Fmi2Status  # type: ignore[import-untyped]

from fullcar_dynamics import CORNERS, OUTPUT_NAMES, PARAMETER_NAMES, FullCarIntegrator

CORNER_NAMES = {"fl": "front-left", "fr": "front-right", "rl": "rear-left", "rr": "rear-right"}

# name -> (start, unit, description); SPEC section 10's values
PARAMETERS = {
    "M": (1200.0, "kg", "sprung mass"),
    "I_pitch": (2100.0, "kg.m2", "pitch inertia of the sprung mass"),
    "I_roll": (460.0, "kg.m2", "roll inertia of the sprung mass"),
    "a": (1.2, "m", "distance from the centre of gravity to the front axle"),
    "b": (1.4, "m", "distance from the centre of gravity to the rear axle"),
    "track_front": (1.5, "m", "front track width (wheels at +/- track_front/2 from the centreline)"),
    "track_rear": (1.5, "m", "rear track width (wheels at +/- track_rear/2 from the centreline)"),
    "m_front": (40.0, "kg", "unsprung mass of each front wheel"),
    "m_rear": (35.0, "kg", "unsprung mass of each rear wheel"),
    "k_front": (20000.0, "N/m", "suspension stiffness of each front corner"),
    "k_rear": (18000.0, "N/m", "suspension stiffness of each rear corner"),
    "c_front": (1500.0, "N.s/m", "suspension damping of each front corner"),
    "c_rear": (1500.0, "N.s/m", "suspension damping of each rear corner"),
    "kt_front": (200000.0, "N/m", "tyre stiffness of each front wheel"),
    "kt_rear": (200000.0, "N/m", "tyre stiffness of each rear wheel"),
}
DAMPINGS = {"c_front", "c_rear"}  # may be zero; every other parameter must be positive

INITIAL_STATE = {
    "heave_0": (0.0, "m", "initial body heave (0: static equilibrium)"),
    "pitch_0": (0.0, "rad", "initial body pitch, positive front up"),
    "roll_0": (0.0, "rad", "initial body roll, positive left side up"),
    **{f"zu_{c}_0": (0.0, "m", f"initial {CORNER_NAMES[c]} unsprung mass displacement") for c in CORNERS},
}

FIXED = {"g": (9.80665, "m/s2", "gravitational acceleration, for the static tyre loads")}

INPUTS = {
    **{f"zr_{c}": ("m", f"road height under the {CORNER_NAMES[c]} tyre") for c in CORNERS},
    **{f"dzr_{c}": ("m/s", f"slope of zr_{c} at the start of the coming communication step (0 holds zr_{c})")
       for c in CORNERS},
    **{f"ddzr_{c}": ("m/s2", f"curvature (second derivative) of zr_{c} across the coming communication step "
                             "(0: a ramp)") for c in CORNERS},
}

LEVER = {"fl": "+ a th + track_front/2 phi", "fr": "+ a th - track_front/2 phi",
         "rl": "- b th + track_rear/2 phi", "rr": "- b th - track_rear/2 phi"}
AXLE = {"fl": "front", "fr": "front", "rl": "rear", "rr": "rear"}
OUTPUTS = {
    "acc_heave": ("m/s2", "body vertical acceleration at the centre of gravity z''"),
    "acc_pitch": ("rad/s2", "body pitch acceleration th''"),
    "acc_roll": ("rad/s2", "body roll acceleration phi''"),
    **{f"travel_{c}": ("m", f"{CORNER_NAMES[c]} suspension travel zu_{c} - (z {LEVER[c]}), positive in compression")
       for c in CORNERS},
    **{f"tyre_defl_{c}": ("m", f"{CORNER_NAMES[c]} tyre deflection zu_{c} - zr_{c}, negative when compressed")
       for c in CORNERS},
    **{f"tyre_load_{c}": ("N", f"{CORNER_NAMES[c]} tyre load: static g (M {'b' if AXLE[c] == 'front' else 'a'}"
                               f"/(2 (a+b)) + m_{AXLE[c]}) + kt_{AXLE[c]} (zr_{c} - zu_{c}); "
                               "below 0 the tyre is off the road") for c in CORNERS},
    "heave": ("m", "body heave z at the centre of gravity, positive up"),
    "pitch": ("rad", "body pitch angle th, positive front up"),
    "roll": ("rad", "body roll angle phi, positive left side up"),
    **{f"zu_{c}": ("m", f"{CORNER_NAMES[c]} unsprung mass displacement, positive up") for c in CORNERS},
    "heave_rate": ("m/s", "body heave velocity z'"),
    "pitch_rate": ("rad/s", "body pitch rate th'"),
    "roll_rate": ("rad/s", "body roll rate phi'"),
    **{f"zu_{c}_rate": ("m/s", f"{CORNER_NAMES[c]} unsprung mass velocity") for c in CORNERS},
}

if tuple(OUTPUTS) != OUTPUT_NAMES or tuple(PARAMETERS) != PARAMETER_NAMES:
    raise ImportError("fullcar's OUTPUTS/PARAMETERS and fullcar_dynamics' names disagree")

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
    "rad/s2": {"rad": 1, "s": -2},
}

EXPERIMENT = DefaultExperiment(start_time=0.0, stop_time=4.5, step_size=0.01)
NAN_OUTPUTS = [float("nan")] * len(OUTPUTS)


def add_units_and_structure(root: Element, units_by_name: dict[str, str]) -> None:
    """Give the model description what PythonFMU leaves out: units and their definitions,
    the physical parameters' lower bound 0 and the initial unknowns FMI 2.0 requires."""
    for sv in root.iter("ScalarVariable"):
        real = sv.find("Real")
        assert real is not None  # every variable here is a Real
        real.set("unit", units_by_name[sv.get("name", "")])
        if sv.get("name") in PARAMETERS:
            real.set("min", "0.0")
    definitions = Element("UnitDefinitions")
    for name in sorted(set(units_by_name.values())):
        SubElement(SubElement(definitions, "Unit", name=name), "BaseUnit", {k: str(v) for k, v in UNITS[name].items()})
    # FMI 2.0 order: CoSimulation, UnitDefinitions, ..., ModelVariables, ModelStructure
    root.insert([child.tag for child in root].index("CoSimulation") + 1, definitions)
    structure = root.find("ModelStructure")
    outputs = None if structure is None else structure.find("Outputs")
    if structure is not None and outputs is not None:
        initial = SubElement(structure, "InitialUnknowns")
        for unknown in outputs:
            SubElement(initial, "Unknown", index=unknown.get("index", ""))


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


class FullCar(Fmi2Slave):
    """Linear passive full car over four roads given by its inputs.

    Refusals never raise (as in the half car: PythonFMU turns an exception into fmi2Fatal
    and frees the slave, so a host that then calls fmi2Terminate crashes): a refused value
    is logged at once (status error, naming the variable and its value), the outputs
    become NaN and every fmi2DoStep returns fmi2Discard until the value is corrected or
    the instance is reset.
    """

    author = "cosim-opt"
    description = "Linear 7-DOF passive full car (heave, pitch, roll, four wheel hops)"
    default_experiment = EXPERIMENT

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.values = {name: start for name, (start, _, _) in {**PARAMETERS, **INITIAL_STATE, **FIXED}.items()}
        self.road = [0.0] * len(INPUTS)  # heights, slopes, curvatures, each fl fr rl rr
        self.outputs = [0.0] * len(OUTPUTS)
        self._problems: dict[str, str] = {}  # parameter name -> why its value is refused
        self._integrator: FullCarIntegrator | None = None  # built at initialisation
        self._units: dict[str, str] = {}
        for name, (_, unit, description) in {**PARAMETERS, **INITIAL_STATE, **FIXED}.items():
            variability = Fmi2Variability.tunable if name in PARAMETERS else Fmi2Variability.fixed
            self._register(Real(name, causality=Fmi2Causality.parameter, variability=variability,
                                description=description, getter=self._getter(self.values, name),
                                setter=lambda v, n=name: self._set_parameter(n, v)), unit)
        for index, (name, (unit, description)) in enumerate(INPUTS.items()):
            self._register(Real(name, causality=Fmi2Causality.input, description=description,
                                getter=self._getter(self.road, index), setter=self._setter(self.road, index)), unit)
        for index, (name, (unit, description)) in enumerate(OUTPUTS.items()):
            # the outputs live in one list that each step replaces
            self._register(Real(name, causality=Fmi2Causality.output, description=description,
                                getter=lambda i=index: self.outputs[i]), unit)

    @staticmethod
    def _getter(store: Any, key: Any) -> Callable[[], float]:
        return lambda: store[key]

    @staticmethod
    def _setter(store: Any, key: Any) -> Callable[[float], None]:
        return lambda v: store.__setitem__(key, v)

    def _register(self, variable: Any, unit: str) -> None:
        self.register_variable(variable)
        self._units[variable.name] = unit

    def to_xml(self, model_options: dict[str, str] = dict()) -> Element:  # noqa: B006 (PythonFMU's signature)
        root: Element = super().to_xml(model_options)
        add_units_and_structure(root, self._units)
        return root

    def _error(self, message: str) -> None:
        self.log(message, Fmi2Status.error)

    def _set_parameter(self, name: str, value: float) -> None:
        self.values[name] = value
        problem = parameter_problem(name, value)
        if problem is not None:
            self._problems[name] = problem
            self._error(f"{problem}; the FMU will not step until it is corrected")
            self._integrator = None
            self.outputs = NAN_OUTPUTS
            return
        self._problems.pop(name, None)
        if name in PARAMETERS and self._integrator is not None:  # a tunable change mid-run keeps the state
            self._integrator = self._build_integrator(self._integrator.x)

    def _build_integrator(self, x: list[float]) -> FullCarIntegrator:
        integrator = FullCarIntegrator({name: self.values[name] for name in (*PARAMETERS, *FIXED)})
        integrator.set_state(x, self.road[:len(CORNERS)])
        return integrator

    def exit_initialization_mode(self) -> None:
        if self._ready():
            assert self._integrator is not None
            self.outputs = self._integrator.outputs

    def _ready(self) -> bool:
        """Can the model step? Logs every reason why not (the cold path)."""
        for problem in self._problems.values():
            self._error(f"{problem}; refusing to step")
        bad_inputs = [(name, value) for name, value in zip(INPUTS, self.road) if not isfinite(value)]
        for name, value in bad_inputs:
            self._error(f"input {name} = {value!r} is not a finite number; refusing to step")
        if self._problems or bad_inputs:
            self.outputs = NAN_OUTPUTS
            return False
        if self._integrator is None:
            x0 = [self.values[name] for name in INITIAL_STATE]
            self._integrator = self._build_integrator(x0 + [0.0] * len(x0))  # at rest
        return True

    def do_step(self, current_time: float, step_size: float) -> bool:
        road = self.road
        # one test on the hot path for all that could be wrong
        if self._integrator is None or not isfinite(sum(road)):
            if not self._ready():
                return False
        assert self._integrator is not None
        if not step_size >= 0:
            self._error(f"communication step {step_size!r} s must be >= 0")
            return False
        n = len(CORNERS)
        self._integrator.advance(step_size, road[:n], road[n:2 * n], road[2 * n:])
        self.outputs = outputs = self._integrator.outputs
        if not isfinite(sum(outputs)):
            self._error(f"the state became non-finite at t = {current_time + step_size} s")
            return False
        return True
