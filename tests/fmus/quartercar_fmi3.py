"""The test quarter car as an FMI 3.0 co-simulation slave (pythonfmu3)."""
from pythonfmu3 import Fmi3Causality, Fmi3Slave, Fmi3Variability, Float64

from quartercar_model import PARAMETERS, outputs, rk4


class QuarterCar3(Fmi3Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        for name, (start, unit, *_rest) in PARAMETERS.items():
            setattr(self, name, start)
            self.register_variable(Float64(name, causality=Fmi3Causality.parameter,
                                           variability=Fmi3Variability.tunable))
        self.road_height = 0.0
        self.body_acc = 0.0
        self.susp_travel = 0.0
        self.register_variable(Float64("road_height", causality=Fmi3Causality.input))
        self.register_variable(Float64("body_acc", causality=Fmi3Causality.output))
        self.register_variable(Float64("susp_travel", causality=Fmi3Causality.output))
        self.x = [0.0, 0.0, 0.0, 0.0]

    def _params(self):
        return {name: getattr(self, name) for name in PARAMETERS}

    def exit_initialization_mode(self):
        self.body_acc, self.susp_travel = outputs(self.x, self.road_height, self._params())

    def do_step(self, current_time, step_size):
        p = self._params()
        self.x = rk4(self.x, self.road_height, p, step_size)
        self.time = current_time + step_size
        self.body_acc, self.susp_travel = outputs(self.x, self.road_height, p)
        return True
