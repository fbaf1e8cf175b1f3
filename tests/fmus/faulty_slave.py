"""A test FMU that fails on purpose in regions of its parameter space.

p1 > 0.85: do_step returns False (fmi2Discard); p1 < 0.15: do_step raises (fmi2Fatal);
p2 > 0.85: the output becomes NaN; p2 < 0.15 (and p1 in [0.15, 0.85]): do_step hangs.
Elsewhere: two smooth conflicting outputs.
"""
import time

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

from fmu_xml import add_initial_unknowns


class FaultySlave(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.p1 = 0.5
        self.p2 = 0.5
        self.road = 0.0
        self.y1 = 0.0
        self.y2 = 0.0
        for name in ("p1", "p2"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))
        self.register_variable(Real("road", causality=Fmi2Causality.input))
        self.register_variable(Real("y1", causality=Fmi2Causality.output))
        self.register_variable(Real("y2", causality=Fmi2Causality.output))

    def to_xml(self, model_options=dict()):
        root = super().to_xml(model_options)
        return add_initial_unknowns(root)

    def do_step(self, current_time, step_size):
        if self.p1 > 0.85:
            return False
        if self.p1 < 0.15:
            raise RuntimeError("injected fault")
        if self.p2 < 0.15:
            time.sleep(3600)
        self.y1 = (self.p1 - 0.2) ** 2 + self.p2 + self.road
        self.y2 = (self.p1 - 0.8) ** 2 + (1.0 - self.p2)
        if self.p2 > 0.85:
            self.y1 = float("nan")
        return True
