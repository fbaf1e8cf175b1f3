"""The test quarter car as an FMI 2.0 PythonFMU slave (declares units and min/max)."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

from fmu_xml import add_initial_unknowns
from quartercar_model import PARAMETERS, outputs, rk4


class QuarterCar2(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name, (start, *_rest) in PARAMETERS.items():
            setattr(self, name, start)
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))
        self.road_height = 0.0
        self.body_acc = 0.0
        self.susp_travel = 0.0
        self.register_variable(Real("road_height", causality=Fmi2Causality.input))
        self.register_variable(Real("body_acc", causality=Fmi2Causality.output))
        self.register_variable(Real("susp_travel", causality=Fmi2Causality.output))
        self.x = [0.0, 0.0, 0.0, 0.0]

    def to_xml(self, model_options=dict()):
        root = super().to_xml(model_options)
        for sv in root.find("ModelVariables"):
            if sv.get("name") in PARAMETERS:
                _, _, low, high, _ = PARAMETERS[sv.get("name")]
                real = sv.find("Real")
                if low is not None:
                    real.set("min", repr(low))
                if high is not None:
                    real.set("max", repr(high))
        return add_initial_unknowns(root)

    def _params(self):
        return {name: getattr(self, name) for name in PARAMETERS}

    def exit_initialization_mode(self):
        self.body_acc, self.susp_travel = outputs(self.x, self.road_height, self._params())

    def do_step(self, current_time, step_size):
        p = self._params()
        self.x = rk4(self.x, self.road_height, p, step_size)
        self.body_acc, self.susp_travel = outputs(self.x, self.road_height, p)
        return True
