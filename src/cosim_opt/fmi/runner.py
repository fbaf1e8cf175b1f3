"""The only module that imports fmpy: open an FMU once, simulate many designs, clean up.

An `FmuRunner` extracts the FMU, reads its model description and instantiates it
once; every simulation then resets the instance, sets parameters by name, drives
the inputs every communication step and records outputs. The instance and the
extracted files are freed by `close()` (also on error, and as a context manager).
FMI 2.0 and 3.0 co-simulation FMUs are supported.
"""
from __future__ import annotations

import os
import shutil
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cosim_opt.errors import FmuError, SimulationError

_STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]


_FUNCTIONS = {False: ("fmi2SetReal", "fmi2SetRealInputDerivatives", "fmi2DoStep", "fmi2GetReal"),
              True: ("fmi3SetFloat64", "-", "fmi3DoStep", "fmi3GetFloat64")}
_compiled: Any = None  # the C master loop's library once loaded; False where it cannot be


def compiled_loop():
    """The C master loop (master.c), compiled once per machine with its C compiler and cached;
    None where that is impossible (then the Python loops run, after one warning)."""
    global _compiled
    if _compiled is None:
        problem = None
        try:
            _compiled = _load_master()
        except Exception as e:  # no compiler, a failed build, no writable folder
            problem = f"{type(e).__name__}: {e}"
        if problem is not None or _compiled is None:
            _compiled = False
            if not os.environ.get("COSIM_OPT_PYTHON_LOOP"):
                warnings.warn(f"the compiled co-simulation loop is not available ({problem}); simulating with the "
                              "Python loop, which is slower per communication step", RuntimeWarning, stacklevel=2)
    return _compiled or None


def _load_master():
    import ctypes
    import hashlib
    import platform
    import subprocess
    import tempfile
    from importlib import resources
    if os.environ.get("COSIM_OPT_PYTHON_LOOP"):  # the reference loops, on request (tests, benchmarks)
        return None
    source = resources.files("cosim_opt.fmi").joinpath("master.c").read_bytes()
    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        raise RuntimeError("no C compiler (cc, gcc) on PATH")
    tag = hashlib.sha256(source + platform.machine().encode() + platform.system().encode()).hexdigest()[:16]
    suffix = ".dll" if platform.system() == "Windows" else ".so"
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "cosim-opt"
    for folder in (cache, Path(tempfile.gettempdir()) / "cosim-opt"):
        library = folder / f"master-{tag}{suffix}"
        try:
            if not library.exists():
                folder.mkdir(parents=True, exist_ok=True)
                c_file = folder / f"master-{tag}.{os.getpid()}.c"
                partial = folder / f"master-{tag}.{os.getpid()}{suffix}"
                c_file.write_bytes(source)
                subprocess.run([compiler, "-O2", "-shared", "-fPIC", str(c_file), "-o", str(partial)], check=True,
                               capture_output=True, timeout=120)
                c_file.unlink()
                os.replace(partial, library)  # atomic: workers compiling at once agree on one file
        except OSError:
            continue  # an unwritable folder: the next one
        lib = ctypes.CDLL(str(library))
        p, n, i, d = ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int, ctypes.c_double
        ip = ctypes.POINTER(ctypes.c_int)
        lib.run_fmi2.argtypes = [p, p, p, p, p, p, n, p, p, p, n, p, p, p, n, p, i, i, p, d, ip, ip]
        lib.run_fmi3.argtypes = [p, p, p, p, p, n, p, p, p, n, p, i, i, p, d, ip, ip]
        lib.run_fmi2.restype = lib.run_fmi3.restype = i
        return lib
    raise RuntimeError("no writable folder for the compiled loop")


class _NoSecondOrder(Exception):
    """The FMU refused a second input derivative: go on with first derivatives only."""


class _CallFailed(Exception):
    """An FMI call returned a status worse than warning."""

    def __init__(self, function: str, status: int, time_s: float | None):
        self.function, self.status, self.time_s = function, status, time_s
        label = _STATUS[status] if 0 <= status < len(_STATUS) else "?"
        at = "" if time_s is None else f" at t = {time_s} s"
        super().__init__(f"{function} failed with status {status} ({label}){at}")
_LOG_KEPT = 50  # messages kept per simulation, the newest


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
        declared = getattr(v, "declaredType", None)
        unit = v.unit or (declared.unit if declared is not None else None)
        out[v.name] = Variable(v.name, v.valueReference, v.causality, v.variability, v.type,
                               unit, v.start, v.min, v.max, v.description)
    return out


def check_archive(path: Path) -> None:
    """Refuse, before anything is extracted, an FMU that is no zip archive or holds paths
    that would land outside its folder (absolute paths, '..', drive letters)."""
    import zipfile
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
    except (zipfile.BadZipFile, OSError) as e:
        raise FmuError(f"{path} is not a readable FMU (an FMU is a zip archive): {e}") from None
    unsafe = []
    for name in names:
        parts = name.replace("\\", "/").split("/")
        if name.startswith(("/", "\\")) or ".." in parts or (len(name) > 1 and name[1] == ":"):
            unsafe.append(name)
    if unsafe:
        raise FmuError(f"{path} holds paths that escape its folder, refused before extraction: "
                       + ", ".join(repr(n) for n in unsafe[:5]))
    if "modelDescription.xml" not in names:
        raise FmuError(f"{path} is not a readable FMU: it has no modelDescription.xml")


def describe_fmu(path: str | Path):
    """The model description of an FMU file, without extracting or instantiating it."""
    from fmpy import read_model_description
    path = Path(path)
    if not path.is_file():
        raise FmuError(f"FMU file not found: {path}")
    check_archive(path)
    try:
        return read_model_description(str(path))
    except Exception as e:
        raise FmuError(f"{path} is not a readable FMU: {e}") from None


def check_runnable(path: str | Path, model_description) -> list[str]:
    """Why this process cannot co-simulate the FMU (empty: it can)."""
    from fmpy import platform, supported_platforms
    problems = []
    if model_description.coSimulation is None:
        problems.append(f"{path} has no co-simulation interface (it is model exchange only); "
                        "export it from its tool as a co-simulation FMU")
    if model_description.fmiVersion not in ("2.0",) and not model_description.fmiVersion.startswith("3."):
        problems.append(f"{path} is FMI {model_description.fmiVersion}: only FMI 2.0 and 3.0 are supported")
    try:
        platforms = supported_platforms(str(path))
    except Exception:
        platforms = []
    if platform not in platforms:
        problems.append(f"{path} has no binary for this platform ({platform}); it has: "
                        f"{', '.join(p for p in platforms if p != 'c-code') or 'none'}")
    return problems


class FmuRunner:
    """One co-simulation FMU, opened once per process and reset per simulation."""

    def __init__(self, path: str | Path, *, workdir: str | Path | None = None):
        """workdir: where to extract it (default: the system's temporary folder)."""
        import tempfile

        from fmpy import extract

        self._unzipdir: str | None = None
        self._fmu = None
        self._log: list[str] = []
        self.path = Path(path)
        self.model_description = describe_fmu(self.path)
        problems = check_runnable(self.path, self.model_description)
        if problems:
            raise FmuError("; ".join(problems))
        self.variables = read_variables(self.model_description)
        self.fmi3 = self.model_description.fmiVersion.startswith("3.")
        self.can_interpolate_inputs = bool(self.model_description.coSimulation.canInterpolateInputs) \
            and not self.fmi3
        self.second_order_inputs = True  # until the FMU refuses them
        self.use_compiled_loop = True  # False: the Python loops (the reference the tests compare with)
        try:
            self._unzipdir = extract(str(self.path), unzipdir=tempfile.mkdtemp(prefix="cosim-opt-", dir=workdir))
            self._fresh = False
            self._instantiate()
        except BaseException:
            self.close()
            raise

    # -- lifecycle -----------------------------------------------------------------
    def _logger(self, *args) -> None:
        # FMI 2: (component, instance, status, category, message); FMI 3: (env, status, category, message)
        status, category, message = args[-3:]
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        self._log.append(f"[{label}] {text}")
        if len(self._log) > 2 * _LOG_KEPT:  # a chatty FMU must not grow memory without bound
            del self._log[:-_LOG_KEPT]

    def _instantiate(self) -> None:
        from fmpy.simulation import instantiate_fmu

        try:
            self._fmu = instantiate_fmu(self._unzipdir, self.model_description, fmi_type="CoSimulation",
                                        logger=self._logger, debug_logging=True)
        except Exception as e:
            raise FmuError(f"cannot instantiate {self.path}: {e}; " + " | ".join(self._log)) from None
        self._fresh = True

    def _discard_instance(self) -> None:
        fmu, self._fmu = self._fmu, None
        if fmu is not None:
            try:
                fmu.freeInstance()
            except Exception:
                pass  # an instance that failed may not free cleanly; the process goes on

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
    def references(self, names) -> list[int]:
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
        if self._fmu is None:
            self._instantiate()
        fmu: Any = self._fmu
        U = np.ascontiguousarray(np.column_stack([np.asarray(v, dtype=float) for v in inputs.values()])) \
            if inputs else np.zeros((grid.n_steps + 1, 0))
        rates = {k: v for k, v in (input_rates or {}).items() if k in inputs} if self.can_interpolate_inputs else {}
        Y = np.empty((grid.n_steps // grid.output_every + 1, len(outputs)))
        self._log = []
        try:
            if not self._fresh:
                fmu.reset()
            self._fresh = False
            self._initialise(fmu, grid, parameters, list(inputs), U[0])
            loop = compiled_loop() if self.use_compiled_loop else None
            if loop is not None:
                self._step_compiled(loop, fmu, grid, list(inputs), U, rates, outputs, Y)
            elif self.fmi3 or rates:
                self._step_with_fmpy(fmu, grid, list(inputs), U, rates, outputs, Y)
            else:
                self._step_fmi2_fast(fmu, grid, list(inputs), U, outputs, Y)
        except _NoSecondOrder:
            self._discard_instance()  # the refused call may have left it in an error state
            self.second_order_inputs = False
            warnings.warn(f"{self.path.name} refuses second input derivatives: it gets the road as a ramp "
                          "across each step (first derivatives only)", RuntimeWarning, stacklevel=2)
            return self.simulate(grid=grid, parameters=parameters, inputs=inputs, outputs=outputs,
                                 input_rates=input_rates)
        except Exception as e:
            # after a failed call the instance state is undefined: the next run gets a new one
            self._discard_instance()
            call = e if isinstance(e, _CallFailed) else None
            status = getattr(e, "status", None) if call is None else call.status
            raise SimulationError(
                f"simulation of {self.path.name} failed: {e}", [m for m in self._log if not m.startswith("[OK]")],
                function=getattr(e, "function", None), time_s=None if call is None else call.time_s,
                status=_STATUS[status] if isinstance(status, int) and 0 <= status < len(_STATUS) else None) from None
        if not np.all(np.isfinite(Y)):
            bad = [outputs[j] for j in range(len(outputs)) if not np.all(np.isfinite(Y[:, j]))]
            raise SimulationError(f"simulation of {self.path.name} produced non-finite values in "
                                  f"{', '.join(bad)}", self._log)
        return Y

    def _initialise(self, fmu, grid: Grid, parameters: dict[str, float], input_names, first_inputs) -> None:
        par_vr, par_values = self.references(parameters), [float(v) for v in parameters.values()]
        in_vr = self.references(input_names)
        if self.fmi3:
            if par_vr:
                fmu.setFloat64(par_vr, par_values)
            fmu.enterInitializationMode(startTime=0.0, stopTime=grid.stop_time_s)
            if in_vr:
                fmu.setFloat64(in_vr, list(first_inputs))
        else:
            fmu.setupExperiment(startTime=0.0, stopTime=grid.stop_time_s)
            if par_vr:
                fmu.setReal(par_vr, par_values)
            fmu.enterInitializationMode()
            if in_vr:
                fmu.setReal(in_vr, list(first_inputs))
        fmu.exitInitializationMode()

    def _step_with_fmpy(self, fmu, grid: Grid, input_names, U, rates, outputs, Y) -> None:
        """The general loop, through fmpy's methods (FMI 3.0, input derivatives)."""
        set_real, get_real = (fmu.setFloat64, fmu.getFloat64) if self.fmi3 else (fmu.setReal, fmu.getReal)
        in_vr, out_vr = self.references(input_names), self.references(outputs)
        rate_vr = self.references(rates)
        second = bool(rates) and self.second_order_inputs
        n = len(rate_vr)
        if second:  # orders 1 and 2 in one call: initial slopes, then curvatures
            derivative_vr, orders = rate_vr + rate_vr, [1] * n + [2] * n
            derivative_rows = np.column_stack([r[1] for r in rates.values()] + [r[2] for r in rates.values()]).tolist()
        elif rates:
            derivative_vr, orders = rate_vr, [1] * n
            derivative_rows = np.column_stack([r[0] for r in rates.values()]).tolist()
        rows = U.tolist()
        t, h, every = grid.times, grid.step_s, grid.output_every
        Y[0] = get_real(out_vr)
        for k in range(grid.n_steps):
            if in_vr:
                set_real(in_vr, rows[k])
            try:
                if rate_vr:
                    try:
                        fmu.setRealInputDerivatives(derivative_vr, orders, derivative_rows[k])
                    except Exception:
                        if second and k == 0:
                            raise _NoSecondOrder from None
                        raise
                fmu.doStep(t[k], h)
            except _NoSecondOrder:
                raise
            except Exception as e:
                status = getattr(e, "status", 3)
                raise _CallFailed(getattr(e, "function", "fmi2DoStep"), status if isinstance(status, int) else 3,
                                  t[k]) from None
            if (k + 1) % every == 0:
                Y[(k + 1) // every] = get_real(out_vr)

    def _step_compiled(self, loop, fmu, grid: Grid, input_names, U, rates, outputs, Y) -> None:
        """The whole stepping loop in C (master.c), the FMU's functions called by address."""
        from ctypes import byref, c_int, c_void_p, cast
        n = len(rates)
        second = bool(rates) and self.second_order_inputs
        in_vr = np.array(self.references(input_names), dtype=np.uint32)
        out_vr = np.array(self.references(outputs), dtype=np.uint32)
        changed = np.ones(grid.n_steps + 1, dtype=np.uint8)
        if not rates:  # an input keeps its value: set it only when it changes (row 0 at initialisation)
            changed[0] = 0
            changed[1:] = np.any(U[1:] != U[:-1], axis=1) if len(input_names) else 0
        if second:
            der_vr = np.array(self.references(rates) * 2, dtype=np.uint32)
            orders = np.array([1] * n + [2] * n, dtype=np.int32)
            D = np.column_stack([r[1] for r in rates.values()] + [r[2] for r in rates.values()])
        elif rates:
            der_vr, orders = np.array(self.references(rates), dtype=np.uint32), np.ones(n, dtype=np.int32)
            D = np.column_stack([r[0] for r in rates.values()])
        else:
            der_vr, orders, D = np.zeros(0, np.uint32), np.zeros(0, np.int32), np.zeros((grid.n_steps + 1, 0))
        D = np.ascontiguousarray(D, dtype=float)
        t = np.ascontiguousarray(grid.times, dtype=float)
        where, which = c_int(0), c_int(0)
        address = getattr(fmu, "_cosim_opt_addresses", None)
        if address is None:  # the FMU's functions, looked up once per loaded library
            address = fmu._cosim_opt_addresses = {name: cast(fmu.dll[name], c_void_p).value
                                                  for name in _FUNCTIONS[self.fmi3] if name != "-"}
        if self.fmi3:
            status = loop.run_fmi3(fmu.component, address["fmi3SetFloat64"], address["fmi3DoStep"],
                                   address["fmi3GetFloat64"], in_vr.ctypes.data, len(in_vr), U.ctypes.data,
                                   changed.ctypes.data, out_vr.ctypes.data, len(out_vr), Y.ctypes.data,
                                   grid.output_every, grid.n_steps, t.ctypes.data, grid.step_s,
                                   byref(where), byref(which))
        else:
            status = loop.run_fmi2(fmu.component, address["fmi2SetReal"], address["fmi2SetRealInputDerivatives"],
                                   address["fmi2DoStep"], address["fmi2GetReal"], in_vr.ctypes.data, len(in_vr),
                                   U.ctypes.data, changed.ctypes.data, der_vr.ctypes.data, len(der_vr),
                                   orders.ctypes.data, D.ctypes.data, out_vr.ctypes.data, len(out_vr), Y.ctypes.data,
                                   grid.output_every, grid.n_steps, t.ctypes.data, grid.step_s,
                                   byref(where), byref(which))
        if status > 1:
            if which.value == 1 and second and where.value == 0:
                raise _NoSecondOrder
            raise _CallFailed(_FUNCTIONS[self.fmi3][which.value], status, float(t[where.value]))

    def _fmi2_functions(self, fmu):
        """fmi2SetReal, fmi2GetReal, fmi2DoStep of fmpy's loaded library, typed for raw
        addresses so that inputs and outputs go straight to and from numpy rows."""
        from ctypes import c_double, c_int, c_size_t, c_void_p
        fast = getattr(fmu, "_cosim_opt_fast", None)
        if fast is None:
            set_real, get_real, do_step = fmu.dll["fmi2SetReal"], fmu.dll["fmi2GetReal"], fmu.dll["fmi2DoStep"]
            for f in (set_real, get_real):
                f.argtypes, f.restype = [c_void_p, c_void_p, c_size_t, c_void_p], c_int
            do_step.argtypes, do_step.restype = [c_void_p, c_double, c_double, c_int], c_int
            fast = fmu._cosim_opt_fast = (set_real, get_real, do_step)
        return fast

    def _step_fmi2_fast(self, fmu, grid: Grid, input_names, U, outputs, Y) -> None:
        """The FMI 2.0 hot loop: one call per input change, step and output sample.

        Inputs are set only when they change (an FMU input keeps its value until set),
        and values move by address, never through Python lists.
        """
        from ctypes import c_uint
        set_real, get_real, do_step = self._fmi2_functions(fmu)
        component = fmu.component
        in_vr = (c_uint * len(input_names))(*self.references(input_names))
        out_vr = (c_uint * len(outputs))(*self.references(outputs))
        n_in, n_out = len(input_names), len(outputs)
        change = np.zeros(grid.n_steps + 1, dtype=bool)
        if n_in:
            change[1:] = np.any(U[1:] != U[:-1], axis=1)  # row 0 was set at initialisation
        changed = change.tolist()
        u_base, u_stride = U.ctypes.data, U.strides[0]
        y_base, y_stride = Y.ctypes.data, Y.strides[0]
        t, h, every = grid.times.tolist(), grid.step_s, grid.output_every
        status = get_real(component, out_vr, n_out, y_base)
        if status > 1:
            raise _CallFailed("fmi2GetReal", status, 0.0)
        for k in range(grid.n_steps):
            if changed[k]:
                status = set_real(component, in_vr, n_in, u_base + k * u_stride)
                if status > 1:
                    raise _CallFailed("fmi2SetReal", status, t[k])
            status = do_step(component, t[k], h, 1)
            if status > 1:
                raise _CallFailed("fmi2DoStep", status, t[k])
            if (k + 1) % every == 0:
                status = get_real(component, out_vr, n_out, y_base + (k + 1) // every * y_stride)
                if status > 1:
                    raise _CallFailed("fmi2GetReal", status, t[k + 1])
