"""A test FMU whose output is the Ishigami function of its parameters (a = 7, b = 0.1),
the classic test of global sensitivity analysis: its Sobol' indices are known in closed form."""
from math import sin

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

from fmu_xml import add_initial_unknowns


class Ishigami(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x1 = self.x2 = self.x3 = 0.0
        self.road = 0.0
        self.y = 0.0
        for name in ("x1", "x2", "x3"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        self.register_variable(Real("road", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def to_xml(self, model_options=dict()):
        return add_initial_unknowns(super().to_xml(model_options))

    def _evaluate(self):
        self.y = sin(self.x1) + 7.0 * sin(self.x2) ** 2 + 0.1 * self.x3 ** 4 * sin(self.x1)

    def exit_initialization_mode(self):
        self._evaluate()

    def do_step(self, current_time, step_size):
        self._evaluate()
        return True
