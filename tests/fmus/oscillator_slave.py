"""A test FMU without inputs: a mass on a spring and damper, released from x0 at rest
(m x'' + c x' + k x = 0), integrated by RK4 in 10 substeps of each communication step."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

from fmu_xml import add_initial_unknowns


class Oscillator(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.m, self.k, self.c, self.x0 = 1.0, 100.0, 2.0, 0.1
        for name in ("m", "k", "c", "x0"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        self.x = self.v = 0.0
        self.register_variable(Real("x", causality=Fmi2Causality.output))
        self.register_variable(Real("v", causality=Fmi2Causality.output))

    def to_xml(self, model_options=dict()):
        return add_initial_unknowns(super().to_xml(model_options))

    def exit_initialization_mode(self):
        self.x, self.v = self.x0, 0.0

    def _rate(self, x, v):
        return v, -(self.k * x + self.c * v) / self.m

    def do_step(self, current_time, step_size):
        h = step_size / 10
        for _ in range(10):
            k1 = self._rate(self.x, self.v)
            k2 = self._rate(self.x + h / 2 * k1[0], self.v + h / 2 * k1[1])
            k3 = self._rate(self.x + h / 2 * k2[0], self.v + h / 2 * k2[1])
            k4 = self._rate(self.x + h * k3[0], self.v + h * k3[1])
            self.x += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            self.v += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        return True
