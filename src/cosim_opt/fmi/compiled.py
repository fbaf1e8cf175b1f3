"""The compiled co-simulation loop: master.c, built once per machine with its C compiler, and
its C signatures written down once (SIGNATURES), used both to load the library (argtypes)
and to turn named values into checked ctypes arguments, so that a wrong value raises a
TypeError here instead of crashing the process inside C."""
from __future__ import annotations

import ctypes
import os
import shutil
import weakref
from operator import itemgetter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence, cast

import numpy as np

from cosim_opt.fmi.plan import (CALLS, DO_STEP, FMI3_ASKED, GET_OUTPUTS, SET_DERIVATIVES, SET_INPUTS, TERMINATED,
                                ComponentFailed, StepPlan, StopRequested, step_failure)

FMI1_REASON = "FMI 1.0: the compiled loop covers FMI 2 and 3"


@dataclass(frozen=True)
class Arg:
    """One C parameter: a scalar of `ctype`, or (dtype set) a pointer to a C-ordered numpy
    array of that element type; size_of: a size_t filled with that array's length."""

    name: str
    ctype: Any
    dtype: Any = None
    size_of: str | None = None


def _array(name: str, dtype: Any) -> Arg:
    return Arg(name, ctypes.c_void_p, np.dtype(dtype))


def _size(name: str, of: str) -> Arg:
    return Arg(name, ctypes.c_size_t, size_of=of)


_FUNCTION, _INT, _DOUBLE = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
SIGNATURES: dict[str, tuple[Arg, ...]] = {  # master.c's functions; all return int (0 or a status)
    "run_system": (_array("component", np.uintp), _array("version", np.int32), _size("n_comp", "version"),
                   _array("set_real", np.uintp), _array("set_derivatives", np.uintp), _array("do_step", np.uintp),
                   _array("get_real", np.uintp), _array("interp", np.int32), _array("in_start", np.int32),
                   _array("in_vr", np.uint32), _array("in_sig", np.int32), _array("in_kind", np.int32),
                   _array("in_der", np.uint8), _array("der_start", np.int32), _array("der_vr", np.uint32),
                   _array("der_order", np.int32), _array("row_start", np.int32), _array("R", np.float64),
                   Arg("n_rows", _INT), _array("changed", np.uint8), _array("every", np.int32),
                   _array("out_start", np.int32), _array("out_vr", np.uint32), _array("out_sig", np.int32),
                   _array("ref_start", np.int32), _array("ref_vr", np.uint32), _array("ref_sig", np.int32),
                   _array("in_gain", np.float64), _array("in_offset", np.float64), _array("S", np.float64),
                   _array("D1", np.float64), _array("D2", np.float64), Arg("n_ext", _INT), Arg("n_sig", _INT),
                   Arg("n_steps", _INT), _array("t", np.float64), Arg("h", _DOUBLE), _array("who", np.int32),
                   _array("where", np.int32), _array("which", np.int32), _array("stopped_at", np.float64)),
}


_POINTER = ctypes.c_void_p
LOG_SIGNATURES: dict[str, tuple[Any, list[Any]]] = {  # master.c's FMU log (fmi/c_log.py): restype, argtypes
    "log_new": (_POINTER, []), "log_free": (None, [_POINTER]), "log_clear": (None, [_POINTER]),
    "log_count": (ctypes.c_longlong, [_POINTER, _INT]), "log_kept": (ctypes.c_longlong, [_POINTER]),
    "log_message": (_INT, [_POINTER, ctypes.c_longlong, ctypes.c_char_p, ctypes.c_size_t]),
}


_NAMED = {function: frozenset(a.name for a in table if a.size_of is None) for function, table in SIGNATURES.items()}
_IN_ORDER = {function: itemgetter(*(a.name for a in table)) for function, table in SIGNATURES.items()}
_BY_NAME = {function: {a.name: a for a in table if a.size_of is None} for function, table in SIGNATURES.items()}
_SIZES = {function: {a.size_of: tuple(b.name for b in table if b.size_of == a.size_of) for a in table if a.size_of}
          for function, table in SIGNATURES.items()}  # an array -> the sizes derived from it
_ADDRESS = ctypes.c_char * 0  # a view of an array's buffer, for its address: a third of .ctypes.data's time


def c_arguments(function: str, values: Mapping[str, Any], checked: Mapping[str, Any] | None = None) -> list[Any]:
    """The arguments of master.c's `function` from named values (sizes are derived): ints,
    floats and arrays' addresses, each checked, which the library's argtypes (bind) convert;
    checked: some of them already turned into C values by c_values (the same design after design)."""
    both = {**(checked or {}), **c_values(function, values)}
    try:
        return list(_IN_ORDER[function](both))
    except KeyError:
        raise TypeError(f"{function}: missing {', '.join(sorted(_NAMED[function] - both.keys()))}") from None


def c_values(function: str, values: Mapping[str, Any]) -> dict[str, Any]:
    """Some of `function`'s named values as C values (checked): an array's address, and the
    size derived from it."""
    out: dict[str, Any] = {}
    args = _BY_NAME[function]
    unexpected = values.keys() - args.keys()
    if unexpected:
        raise TypeError(f"{function}: unexpected {', '.join(sorted(unexpected))}")
    for name, value in values.items():
        arg = args[name]
        if arg.dtype is not None:
            if not isinstance(value, np.ndarray) or value.dtype != arg.dtype or not value.flags.c_contiguous:
                got = f"{value.dtype} array" if isinstance(value, np.ndarray) else type(value).__name__
                raise TypeError(f"{function}: {arg.name} must be a C-ordered {arg.dtype} array, not {got}")
            out[name] = ctypes.addressof(_ADDRESS.from_buffer(cast(Any, value))) if value.flags.writeable \
                else value.ctypes.data
            for size in _SIZES[function].get(name, ()):
                out[size] = value.size
        else:
            number = (int, float) if arg.ctype is _DOUBLE else int
            if isinstance(value, bool) or not isinstance(value, number):
                raise TypeError(f"{function}: {arg.name} must be {'a number' if arg.ctype is _DOUBLE else 'an int'}, "
                                f"not {type(value).__name__}")
            out[name] = value
    return out


def bind(library: ctypes.CDLL) -> ctypes.CDLL:
    """Declare master.c's functions on its loaded library, from SIGNATURES."""
    for name, table in SIGNATURES.items():
        getattr(library, name).argtypes = [a.ctype for a in table]
        getattr(library, name).restype = ctypes.c_int
    for name, (restype, argtypes) in LOG_SIGNATURES.items():
        getattr(library, name).restype, getattr(library, name).argtypes = restype, argtypes
    return library


_compiled: ctypes.CDLL | None = None
_unavailable: str | None = None  # why the compiled loop cannot run here, once known


def compiled_loop() -> tuple[ctypes.CDLL | None, str | None]:
    """(master.c's library, None), built and cached once per machine; or (None, why not). It
    holds the FMUs' logger too (fmi/c_log.py)."""
    global _compiled, _unavailable
    if _compiled is None and _unavailable is None:
        if os.environ.get("COSIM_OPT_PYTHON_LOOP"):
            _unavailable = "COSIM_OPT_PYTHON_LOOP is set"
        else:
            try:
                _compiled = bind(_build_master())
            except Exception as e:  # no compiler, a failed build, no writable folder
                _unavailable = str(e) if isinstance(e, RuntimeError) else f"{type(e).__name__}: {e}"
    return _compiled, _unavailable


def _build_master() -> ctypes.CDLL:
    import hashlib
    import platform
    import subprocess
    import tempfile
    from importlib import resources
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
        return ctypes.CDLL(str(library))
    raise RuntimeError("no writable folder for the compiled loop")


def _addresses(fmu: Any, fmi3: bool) -> dict[str, int]:
    """The FMU's own functions by address, looked up once per loaded library."""
    found = getattr(fmu, "_cosim_opt_addresses", None)
    if found is None:
        names = [n for n in CALLS[3 if fmi3 else 2] if n != "fmi3SetRealInputDerivatives"]
        found = {n: ctypes.cast(fmu.dll[n], ctypes.c_void_p).value for n in names}
        fmu._cosim_opt_addresses = found
    return found


def covers(plan: StepPlan) -> str | None:
    """Why the compiled loop cannot run this plan (None: it can)."""
    if any(c.version == 1 for c in plan.components):
        return FMI1_REASON
    if any(c.float32_in.any() or c.float32_out.any() for c in plan.components):
        return "Float32 inputs or outputs: the compiled loop sets and gets Float64 only"
    return None


def run_compiled_loop(library: ctypes.CDLL, fmus: Sequence[Any], plan: StepPlan) -> None:
    """The whole stepping loop in C (master.c's run_system), the FMUs' functions called by address;
    outputs into plan.S."""
    comps = plan.components
    n = plan.grid.n_steps
    n_ext = plan.D1.shape[1]
    for name, columns in (("S", len(plan.signals)), ("D1", n_ext), ("D2", n_ext), ("R", plan.layout.row_columns)):
        table = getattr(plan, name)  # C reads and writes these by index: a short table would crash it
        if table.shape != (n + 1, columns) or not table.flags.c_contiguous:
            raise ValueError(f"run_system: {name} has the shape {table.shape}, not {(n + 1, columns)} (C order)")
    if any(changed.shape != (n + 1,) for changed in plan.changed):
        raise ValueError(f"run_system: a component's changed has not {n + 1} points")
    made = plan.layout.compiled
    if not made:  # what depends on the names alone: made and checked once per layout
        arrays = _layout_arguments(plan)
        made.update(arrays=arrays, c=c_values("run_system", arrays))
    # the same instances simulation after simulation: checked once (weakly held: a runner not closed
    # is still freed with its unpacked files)
    instances = (tuple(weakref.ref(f) for f in fmus), tuple(f.component for f in fmus))
    if made.get("instances") != instances:
        arrays = _instance_arguments(fmus, comps)  # kept with their addresses: C reads them
        made.update(instances=instances, instance_arrays=arrays, checked={**made["c"], **c_values("run_system", arrays)})
    who, where, which, stopped_at = (made["arrays"][name] for name in ("who", "where", "which", "stopped_at"))
    values: dict[str, Any] = dict(
        changed=plan.changed[0] if len(comps) == 1 else np.concatenate(plan.changed),
        S=plan.S, D1=plan.D1, D2=plan.D2, R=plan.R)
    status = library.run_system(*c_arguments("run_system", values, made["checked"]))
    if status == 0:
        return
    failed = comps[int(who[0])]
    error: Exception = StopRequested(float(stopped_at[0]), FMI3_ASKED) if status == TERMINATED else \
        step_failure(fmus[int(who[0])], failed, int(which[0]), int(where[0]), status)
    raise ComponentFailed(failed.name, error)


def _instance_arguments(fmus: Sequence[Any], comps: Sequence[Any]) -> dict[str, Any]:
    """run_system's arguments of the FMU instances: the instances and their functions' addresses."""
    addresses = [_addresses(f, c.version == 3) for f, c in zip(fmus, comps)]

    def column(call: int) -> np.ndarray:
        return np.array([a.get(CALLS[c.version][call], 0) for a, c in zip(addresses, comps)], np.uintp)
    return dict(component=np.array([f.component for f in fmus], np.uintp), set_real=column(SET_INPUTS),
                set_derivatives=column(SET_DERIVATIVES), do_step=column(DO_STEP), get_real=column(GET_OUTPUTS))


def _layout_arguments(plan: StepPlan) -> dict[str, Any]:
    """run_system's arguments that depend on the plan's names alone (its layout), and the
    arrays its failure is reported in (read right after each call)."""
    comps = plan.components

    def starts(sizes: list[int]) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(sizes)]).astype(np.int32)

    def joined(field: str, dtype: Any) -> np.ndarray:
        return np.ascontiguousarray(np.concatenate([getattr(c, field) for c in comps]), dtype=dtype)

    return dict(
        n_ext=plan.D1.shape[1], n_sig=len(plan.signals), n_steps=plan.grid.n_steps, h=plan.grid.step_s,
        n_rows=plan.layout.row_columns, who=np.zeros(1, np.int32), where=np.zeros(1, np.int32),
        which=np.zeros(1, np.int32), stopped_at=np.zeros(1),
        t=plan.times, version=np.array([c.version for c in comps], np.int32), interp=np.array([c.interpolation for c in comps], np.int32),
        in_start=starts([c.in_vr.size for c in comps]), in_vr=joined("in_vr", np.uint32),
        in_sig=joined("in_signal", np.int32), in_kind=joined("in_kind", np.int32), in_der=joined("in_der", np.uint8),
        der_start=starts([c.der_vr.size for c in comps]), der_vr=joined("der_vr", np.uint32),
        der_order=joined("der_order", np.int32), row_start=np.array([c.row_start for c in comps], np.int32),
        every=np.array([c.every for c in comps], np.int32),
        out_start=starts([c.out_vr.size for c in comps]), out_vr=joined("out_vr", np.uint32),
        out_sig=joined("out_signal", np.int32), ref_start=starts([c.refresh_vr.size for c in comps]),
        ref_vr=joined("refresh_vr", np.uint32), ref_sig=joined("refresh_signal", np.int32),
        in_gain=joined("in_gain", np.float64), in_offset=joined("in_offset", np.float64))
