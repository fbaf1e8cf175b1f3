"""The only module that imports fmpy: open an FMU once, simulate many designs, clean up.

An `FmuRunner` extracts the FMU, reads its model description and instantiates it
once; every simulation then resets the instance, sets parameters by name, drives
the inputs every communication step and records outputs. The instance and the
extracted files are freed by `close()` (also on error, and as a context manager).
"""
from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import FmuError, SimulationError

_STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]


@dataclass(frozen=True)
class Variable:
    """What a model description says of one variable."""

    name: str
    value_reference: int
    causality: str
    variability: str
    type: str
    unit: str | None
    start: str | None
    min: str | None
    max: str | None
    description: str | None


@dataclass(frozen=True)
class Grid:
    """Communication points t_k = k * step_s, k = 0..n_steps; outputs every `output_every` steps."""

    stop_time_s: float
    step_s: float
    output_every: int = 1

    @property
    def n_steps(self) -> int:
        return int(round(self.stop_time_s / self.step_s))

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.n_steps + 1) * self.step_s

    @property
    def output_times(self) -> np.ndarray:
        return self.times[:: self.output_every]


def read_variables(model_description) -> dict[str, Variable]:
    """Name -> Variable for every model variable."""
    out = {}
    for v in model_description.modelVariables:
        unit = v.unit or (v.declaredType.unit if getattr(v, "declaredType", None) is not None else None)
        out[v.name] = Variable(v.name, v.valueReference, v.causality, v.variability, v.type,
                               unit, v.start, getattr(v, "min", None), getattr(v, "max", None),
                               v.description)
    return out


class FmuRunner:
    """One co-simulation FMU, opened once per process and reset per simulation."""

    def __init__(self, path: str | Path):
        from fmpy import extract, read_model_description

        self._unzipdir: str | None = None
        self._fmu = None
        self._log: list[str] = []
        self.path = Path(path)
        if not self.path.is_file():
            raise FmuError(f"FMU file not found: {self.path}")
        try:
            self._unzipdir = extract(str(self.path))
            self.model_description = read_model_description(self._unzipdir)
        except Exception as e:
            self.close()
            raise FmuError(f"cannot read FMU {self.path}: {e}") from None
        if self.model_description.coSimulation is None:
            self.close()
            raise FmuError(f"{self.path} has no co-simulation interface (model exchange only)")
        self.variables = read_variables(self.model_description)
        self.fmi_version = self.model_description.fmiVersion
        self._fresh = False
        self._instantiate()

    # -- lifecycle -----------------------------------------------------------------
    def _logger(self, *args) -> None:
        # FMI 2: (component, instance, status, category, message); FMI 3: (env, status, category, message)
        status, category, message = args[-3:]
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        self._log.append(f"[{label}] {text}")

    def _instantiate(self) -> None:
        from fmpy.simulation import instantiate_fmu

        try:
            self._fmu = instantiate_fmu(self._unzipdir, self.model_description, fmi_type="CoSimulation",
                                        logger=self._logger)
        except Exception as e:
            raise FmuError(f"cannot instantiate {self.path}: {e}; " + " | ".join(self._log)) from None
        self._fresh = True

    def _discard_instance(self) -> None:
        fmu, self._fmu = self._fmu, None
        if fmu is None:
            return
        try:
            fmu.freeInstance()
        except Exception:
            pass  # an instance that failed fatally may not free cleanly; the process goes on

    def close(self) -> None:
        """Free the instance and delete the extracted files (idempotent)."""
        self._discard_instance()
        if self._unzipdir is not None:
            shutil.rmtree(self._unzipdir, ignore_errors=True)
            self._unzipdir = None

    def __enter__(self) -> "FmuRunner":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        self.close()

    # -- simulation ----------------------------------------------------------------
    def references(self, names: list[str]) -> list[int]:
        return [self.variables[n].value_reference for n in names]

    def simulate(self, *, grid: Grid, parameters: dict[str, float], inputs: dict[str, np.ndarray],
                 outputs: list[str]) -> np.ndarray:
        """Simulate one design; returns outputs sampled at grid.output_times, shape (n, len(outputs)).

        inputs maps an input name to its value at each communication point (n_steps + 1 values);
        the value at t_k is set before the step from t_k to t_k+1.
        """
        if self._fmu is None:
            self._instantiate()
        fmu = self._fmu
        n = grid.n_steps
        t = grid.times
        h = grid.step_s
        in_vr = self.references(list(inputs))
        in_values = np.column_stack([np.asarray(v, dtype=float) for v in inputs.values()]).tolist() \
            if inputs else [[] for _ in range(n + 1)]
        out_vr = self.references(outputs)
        par_names = list(parameters)
        par_vr = self.references(par_names)
        par_values = [float(parameters[k]) for k in par_names]
        every = grid.output_every
        samples = []
        self._log = []
        try:
            if not self._fresh:
                fmu.reset()
            self._fresh = False
            fmu.setupExperiment(startTime=0.0, stopTime=grid.stop_time_s)
            if par_vr:
                fmu.setReal(par_vr, par_values)
            fmu.enterInitializationMode()
            if in_vr:
                fmu.setReal(in_vr, in_values[0])
            fmu.exitInitializationMode()
            samples.append(fmu.getReal(out_vr))
            for k in range(n):
                if in_vr:
                    fmu.setReal(in_vr, in_values[k])
                fmu.doStep(t[k], h)
                if (k + 1) % every == 0:
                    samples.append(fmu.getReal(out_vr))
        except Exception as e:
            # after a failed call the instance state is undefined: start the next run on a new one
            self._discard_instance()
            raise SimulationError(f"simulation of {self.path.name} failed: {e}", self._log) from None
        return np.asarray(samples, dtype=float)
