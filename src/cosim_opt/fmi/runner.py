"""The FMU runner: open an FMU once, simulate many designs, clean up.

An `FmuRunner` unpacks the FMU, reads its model description and instantiates it once
(the first load is tried in a child process: see preflight); every simulation then resets
the instance, sets parameters by name, and steps it as a system of one component fed by the
study (fmi/stack.py: the same plan, initialisation and loops as a system) in the compiled loop
(master.c) or, where none can be built, the Python reference loop. A SystemRunner holds one
FmuRunner per component, as its handle (instance, start values, log). The instance and the
unpacked files are freed by `close()` (also on error, and as a context manager).
FMI 2.0 and 3.0 co-simulation FMUs run in either loop; FMI 1.0 co-simulation FMUs, and FMI 3
Float32 inputs and outputs, in the Python loop; an FMU with only a model-exchange interface
through FMPy's CVODE solver (fmi/model_exchange.py). An FMU that asks to stop ends its
simulation there: a SimulationError "the FMU terminated at t = ... s".

The FMU is instantiated with debug logging off and, for FMI 2 and 3 co-simulation, a logger
written in C (fmi/c_log.py), so that a chatty FMU costs no Python callback per call, even one
that logs every call whatever its categories; its warnings and errors still reach the failure
reasons (FMI lets an FMU report those whatever loggingOn says, and the categories of warnings
and errors that its model description declares are turned on), read from C when a design fails.
COSIM_OPT_FMU_LOGGING=1 (`cosim-opt ... --fmu-logging`) turns it on, with fmpy's Python logger,
for a failed design's full log.
"""
from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cosim_opt.errors import FmuError, SimulationError
from cosim_opt.fmi.c_log import CLog, c_log
from cosim_opt.fmi.model import (Grid, ModelDescription, Variable, check_runnable, describe_fmu, is_model_exchange,
                                 range_problem, read_variables, step_problem)
from cosim_opt.fmi.loop_info import FMU_LOGGING, fmu_logging_requested, loop_info_for
from cosim_opt.fmi.model_exchange import SOLVER, simulate_model_exchange
from cosim_opt.fmi.plan import EXTERNAL, StopRequested, Wiring, status_label
from cosim_opt.fmi.preflight import check_first_load
from cosim_opt.fmi.scratch import discard, unpack
from cosim_opt.fmi.stack import Stack, simulation_error

__all__ = ["FmuRunner", "Grid", "Variable", "check_runnable", "describe_fmu", "read_variables", "FMU_LOGGING",
           "fmu_logging_requested"]

LOG_KEPT = 50  # messages kept per simulation, the newest
PROBLEM_CATEGORY = re.compile("warning|discard|error|fatal", re.IGNORECASE)  # e.g. logStatusError


class FmuRunner:
    """One FMU, opened once per process and reset per simulation."""

    def __init__(self, path: str | Path, *, workdir: str | Path | None = None,
                 debug_logging: bool | None = None) -> None:
        """workdir: where to unpack it (default: this process's folder in the temporary folder);
        debug_logging: the FMU's loggingOn (default: fmu_logging_requested())."""
        self._c_log: CLog | None = None  # the FMU logs into C (fmi/c_log.py), or else into _messages
        self._unzipdir: Path | None = None
        self._fmu: Any = None
        self._messages: list[str] = []
        self.path = Path(path)
        self.model_description: ModelDescription = describe_fmu(self.path)
        problems = check_runnable(self.path, self.model_description)
        if problems:
            raise FmuError("; ".join(problems))
        self.variables = read_variables(self.model_description)
        self.sources: dict[str, str] = {}  # connected input -> its source: a system's (SystemRunner); none here
        self.version = int(self.model_description.fmiVersion.split(".")[0])
        self.fmi3 = self.version == 3
        self.model_exchange = is_model_exchange(self.model_description)
        self.can_interpolate_inputs = self.version == 2 and not self.model_exchange \
            and bool(self.model_description.coSimulation.canInterpolateInputs)
        self._stack = Stack(self.path.name)  # its wirings, and why the last plan needed the Python loop
        self.second_order_inputs = True  # until the FMU refuses them
        self.use_compiled_loop = True  # False: the Python reference loop (the tests compare with it)
        self.debug_logging = fmu_logging_requested() if debug_logging is None else debug_logging
        try:
            self._unzipdir = unpack(self.path, None if workdir is None else Path(workdir))
            self._fresh = False
            if self.version > 1 and not self.model_exchange:  # the child instantiates FMI 2 and 3 CS only
                check_first_load(self.path, self._unzipdir, self.model_description)
                self._c_log = None if self.debug_logging else c_log()
            self._instantiate()
            if self.model_exchange:  # instantiated to check it can be: FMPy makes its own per simulation
                self.discard_instance()
        except BaseException:
            self.close()
            raise

    @property
    def loop_info(self) -> dict[str, Any]:
        """Which loop simulates and how (see loop_info_for), as this runner has found it."""
        info = loop_info_for(self.model_description, compiled=self.use_compiled_loop,
                            second_order=self.second_order_inputs, fmu_logging=self.debug_logging)
        if self._stack.python_reason is not None:
            info.update(loop="python", reason=self._stack.python_reason)
        return info

    @property
    def guid(self) -> str:
        return str(self.model_description.guid)

    def step_problems(self, step_s: float) -> list[str]:
        """A communication step that is no whole multiple of the FMU's fixed step."""
        problem = step_problem(self.model_description, step_s, self.path.name)
        return [problem] if problem else []

    @property
    def instance(self) -> Any:
        """The fmpy FMU2Slave / FMU3Slave (None between a failure and the next simulation)."""
        return self._fmu

    # -- lifecycle -----------------------------------------------------------------
    @property
    def _log(self) -> Sequence[str]:
        """The FMU's messages since its instance was last made fresh (read from C when looked at)."""
        return self._c_log if self._c_log is not None else self._messages

    def _logger(self, *args: Any) -> None:
        # FMI 2: (component, instance, status, category, message); FMI 3: (env, status, category, message)
        status, category, message = args[-3:]
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        self._messages.append(f"[{status_label(status)}] {text}")
        if len(self._messages) > 2 * LOG_KEPT:  # a chatty FMU must not grow memory without bound
            del self._messages[:-LOG_KEPT]

    def _instantiate(self) -> None:
        from fmpy.simulation import instantiate_fmu

        try:
            kind = "ModelExchange" if self.model_exchange else "CoSimulation"
            if self._c_log is not None:
                self._fmu = self._instantiate_logging_in_c(self._c_log)
            else:
                self._fmu = instantiate_fmu(str(self._unzipdir), self.model_description, fmi_type=kind,
                                            logger=self._logger, debug_logging=self.debug_logging)
        except Exception as e:
            raise FmuError(f"cannot instantiate {self.path}: {e}; " + " | ".join(self._log)) from None
        self._fresh = True
        # Some FMUs (PythonFMU) log nothing at all with logging off, errors included: where the
        # model description names categories of warnings and errors, turn on those alone
        problems = [c.name for c in self.model_description.logCategories if PROBLEM_CATEGORY.search(c.name)]
        if not self.debug_logging and problems:
            try:
                self._fmu.setDebugLogging(True, problems)
            except Exception:
                pass  # an FMU that refuses keeps logging what it logs with logging off

    def _instantiate_logging_in_c(self, log: CLog) -> Any:
        """An FMI 2 / 3 co-simulation instance, logging off, whose logger is master.c's, into `log`
        (its componentEnvironment / instanceEnvironment): fmpy's instantiate with that logger."""
        from fmpy import calloc, fmi2, fmi3, free
        md = self.model_description
        assert self._unzipdir is not None  # instantiated while the runner is open
        arguments = dict(guid=md.guid, unzipDirectory=str(self._unzipdir),
                         modelIdentifier=md.coSimulation.modelIdentifier)
        if self.version == 2:
            fmu = fmi2.FMU2Slave(**arguments)
            callbacks = fmi2.fmi2CallbackFunctions()
            callbacks.logger = fmi2.fmi2CallbackLoggerTYPE(log.fmi2_logger)
            callbacks.allocateMemory = fmi2.fmi2CallbackAllocateMemoryTYPE(calloc)
            callbacks.freeMemory = fmi2.fmi2CallbackFreeMemoryTYPE(free)
            callbacks.componentEnvironment = log.address
            fmu.instantiate(callbacks=callbacks, loggingOn=False)  # fmpy keeps the callbacks
            return fmu
        fmu = fmi3.FMU3Slave(**arguments)
        fmu.logMessage = fmi3.fmi3LogMessageCallback(log.fmi3_logger)
        fmu.intermediateUpdate = fmi3.fmi3IntermediateUpdateCallback()
        no_variables = (fmi3.fmi3ValueReference * 0)()
        fmu.component = fmu.fmi3InstantiateCoSimulation(
            fmu.instanceName.encode("utf-8"), md.guid.encode("utf-8"),
            (str(self._unzipdir / "resources") + os.sep).encode("utf-8"), False, False, False, False,
            no_variables, 0, fmi3.fmi3InstanceEnvironment(log.address), fmu.logMessage, fmu.intermediateUpdate)
        if not fmu.component:
            raise Exception("Failed to instantiate FMU")  # fmpy's words
        return fmu

    def fresh_instance(self) -> Any:
        """The instance, reset (FMI 1.0: made anew, fmiResetSlave being optional) unless it is
        new, ready for a simulation; its log emptied."""
        self._messages = []
        if self._c_log is not None:
            self._c_log.clear()
        if self._fmu is None:
            self._instantiate()
        elif not self._fresh and self.version == 1:
            self.discard_instance()
            self._instantiate()
        elif not self._fresh:
            self._fmu.reset()
        self._fresh = False
        return self._fmu

    def discard_instance(self) -> None:
        fmu, self._fmu = self._fmu, None
        if fmu is not None:
            try:
                fmu.freeInstance()
            except Exception:
                pass  # an instance that failed may not free cleanly; the process goes on

    def close(self) -> None:
        """Free the instance and delete the unpacked files (idempotent)."""
        self.discard_instance()
        if self._c_log is not None:  # after the instance, which may log until it is freed
            self._c_log.free()
            self._c_log = None
        if self._unzipdir is not None:
            discard(self._unzipdir)
            self._unzipdir = None

    def __enter__(self) -> "FmuRunner":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        if hasattr(self, "_unzipdir"):
            self.close()

    # -- simulation ----------------------------------------------------------------
    def references(self, names: Any) -> list[int]:
        """The value references of these variable names, in order."""
        return [self.variables[n].value_reference for n in names]

    def simulate(self, *, grid: Grid, parameters: dict[str, float], inputs: dict[str, np.ndarray],
                 outputs: list[str], input_rates: dict[str, tuple[np.ndarray, ...]] | None = None) -> np.ndarray:
        """Simulate one design; returns outputs sampled at grid.output_times, shape (n, len(outputs)).

        inputs maps an input name to its value at each communication point (n_steps + 1
        values); the value at t_k is set before the step from t_k to t_k+1. input_rates maps
        an input to (ramp slopes, initial slopes, curvatures), each of that shape: where the FMU
        can interpolate inputs, it gets the initial slope and the curvature as first and second
        input derivatives, or the ramp's slope alone if it refuses the second (one warning).
        """
        if self.model_exchange:
            return self._simulate_model_exchange(grid, parameters, inputs, outputs)
        return self._stack.simulate([("", self)], self._wiring_of_one, grid, [parameters], inputs, outputs,
                                    input_rates, compiled=self.use_compiled_loop)

    def _wiring_of_one(self, inputs: list[str], outputs: list[str]) -> tuple[list[Wiring], list[str]]:
        """wiring() as the stack takes a system's: one Wiring per component."""
        wiring, read_as = self.wiring(inputs, outputs)
        return [wiring], read_as

    def wiring(self, inputs: list[str], outputs: list[str]) -> tuple[Wiring, list[str]]:
        """The FMU as a system's one component: every input fed by the study (its derivatives, where
        it can interpolate inputs, those the study gives), every output read from the FMU (an input
        read as an output too: its own signal, the value the FMU holds)."""
        interpolation = (2 if self.second_order_inputs else 1) if self.can_interpolate_inputs else 0
        read_as = [f"{n} (read)" if n in inputs else n for n in outputs]
        wiring = Wiring("", self.version, interpolation,
                        tuple((self.variables[n].value_reference, n, EXTERNAL) for n in inputs),
                        tuple((self.variables[n].value_reference, s) for n, s in zip(outputs, read_as)),
                        float32_in=tuple(self.variables[n].type == "Float32" for n in inputs),
                        float32_out=tuple(self.variables[n].type == "Float32" for n in outputs))
        return wiring, read_as

    def problem_log(self) -> list[str]:
        """debug logging on: the whole log was asked for; off: an FMU's OK messages are noise."""
        return [m for m in self._log if self.debug_logging or not m.startswith("[OK]")]

    def set_start_values(self, fmu: Any, parameters: dict[str, float]) -> None:
        """Set values by name, each through the setter of its declared type (setReal, setInteger,
        setBoolean; FMI 3 setFloat64, setInt32, ...): a whole number for an integer or an
        enumeration, 0 or 1 for a boolean, within the range of its type (a wider one would wrap in
        the setter's ctypes array), else refused before any is set."""
        by_setter: dict[str, tuple[list[int], list[Any]]] = {}
        for name, value in parameters.items():
            v = self.variables[name]
            kind = ("Int64" if self.fmi3 else "Integer") if v.type == "Enumeration" else v.type
            typed: Any = float(value)
            if kind not in ("Real", "Float64", "Float32"):
                if not typed.is_integer() or (kind == "Boolean" and typed not in (0, 1)):
                    allowed = "0 or 1" if kind == "Boolean" else "a whole number"
                    raise FmuError(f"{name} is {v.type} in {self.path.name}: {value!r} is not {allowed}")
                typed = bool(typed) if kind == "Boolean" else int(typed)
            problem = range_problem(kind, typed, self.path.name)
            if problem:
                raise FmuError(f"{name} = {value!r}: {problem}")
            refs, values = by_setter.setdefault(f"set{kind}", ([], []))
            refs.append(v.value_reference)
            values.append(typed)
        for setter, (refs, values) in by_setter.items():
            getattr(fmu, setter)(refs, values)

    def _simulate_model_exchange(self, grid: Grid, parameters: dict[str, float], inputs: dict[str, np.ndarray],
                                 outputs: list[str]) -> np.ndarray:
        self._messages = []
        try:
            if self._unzipdir is None:
                raise FmuError(f"{self.path.name}: the runner is closed")
            Y = simulate_model_exchange(self._unzipdir, self.model_description, grid=grid, start_values=parameters,
                                        inputs=inputs, outputs=outputs, logger=self._logger,
                                        debug_logging=self.debug_logging)
        except StopRequested as e:
            raise simulation_error(self.path.name, "", e, self.problem_log()) from None
        except Exception as e:  # FMPy's CVODE or an FMI call of the FMU
            raise SimulationError(f"simulation of {self.path.name} (model exchange, {SOLVER}) failed: {e}",
                                  self.problem_log(), function=getattr(e, "function", None)) from None
        if not np.all(np.isfinite(Y)):
            bad = [outputs[j] for j in range(len(outputs)) if not np.all(np.isfinite(Y[:, j]))]
            raise SimulationError(f"simulation of {self.path.name} produced non-finite values in "
                                  f"{', '.join(bad)}", self._log)
        return Y
