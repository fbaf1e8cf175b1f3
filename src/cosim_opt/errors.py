"""The exceptions cosim-opt raises; the CLI catches CosimOptError, prints one line, exits non-zero.

CosimOptError            base of everything below
├── StudyError(ValueError)       a study does not fit the FMU or is malformed (exit 2)
├── FmuError(RuntimeError)       an FMU cannot be opened or instantiated
│   └── SystemDescriptionError   a system's SSD is malformed or cannot be co-simulated (a StudyError too: exit 2)
├── SimulationError(RuntimeError) one simulation failed (an FMI call returned a non-OK status)
└── AllDesignsFailed             every design of a generation failed: the run stops
"""
from collections.abc import Sequence


class CosimOptError(Exception):
    """Base of all errors that cosim-opt reports to its user."""


class StudyError(CosimOptError, ValueError):
    """The study is malformed or does not fit the FMU; lists every problem at once."""

    def __init__(self, problems: list[str]):
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))


class FmuError(CosimOptError, RuntimeError):
    """The FMU file cannot be opened, read or instantiated."""


class SystemDescriptionError(StudyError, FmuError):
    """A system (.ssp, .ssd) that cannot be co-simulated as its SSD describes it: bad input, like
    a study that does not fit its FMU, with every problem at once (what the SSD names, not an FMU
    that cannot be read)."""


class SimulationError(CosimOptError, RuntimeError):
    """One simulation failed: which FMI function, with which status, at which time (when an
    FMI call failed; None for e.g. non-finite outputs), and the FMU's own log messages."""

    def __init__(self, message: str, log: Sequence[str] | None = None, *, function: str | None = None,
                 status: str | None = None, time_s: float | None = None):
        self.log = list(log or [])
        self.function, self.status, self.time_s = function, status, time_s
        self.message = message
        detail = "; FMU log: " + " | ".join(self.log) if self.log else ""
        super().__init__(message + detail)


class AllDesignsFailed(CosimOptError):
    """Every design of a generation failed: there is nothing to optimise with."""
