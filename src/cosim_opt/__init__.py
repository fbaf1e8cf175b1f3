"""cosim-opt: multi-objective design optimisation of vehicles through FMI co-simulation."""

__version__ = "0.1.0"
