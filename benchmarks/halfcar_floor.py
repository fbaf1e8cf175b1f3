"""A do-nothing FMU with halfcar.fmu's interface: the floor that the FMI calls alone cost."""
from pythonfmu import Fmi2Slave

from halfcar import register_interface


class HalfCarFloor(Fmi2Slave):
    """Same variables as HalfCar; do_step does nothing."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        register_interface(self)

    def do_step(self, current_time, step_size):
        return True
