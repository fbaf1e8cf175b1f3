"""Helpers shared by the benchmarks: build the FMUs once, time callables side by side."""
from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path
from typing import Any, Callable

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import build_fmu  # noqa: E402,F401  (re-exported for the benchmark scripts)



def build_floor_fmu(dest: Path) -> Path:
    """The do-nothing FMU of halfcar.fmu's interface (benchmarks/halfcar_floor.py)."""
    from pythonfmu import FmuBuilder
    src = ROOT / "fmu_src"
    if str(src) not in sys.path:
        sys.path.insert(0, str(src))  # the floor's slave imports the half car's interface
    return Path(FmuBuilder.build_FMU(ROOT / "benchmarks" / "halfcar_floor.py", dest=dest,
                                     project_files=[src / "halfcar.py", src / "halfcar_dynamics.py"]))


def interleaved_times(candidates: dict[str, Callable[[], object]], repeats: int) -> dict[str, list[float]]:
    """Wall times of each callable, run in turn (A B C A B C ...) so drift hits all alike."""
    times: dict[str, list[float]] = {k: [] for k in candidates}
    for fn in candidates.values():  # warm-up
        fn()
    for _ in range(repeats):
        for name, fn in candidates.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return times


def interleaved_medians(candidates: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    return {k: statistics.median(v) for k, v in interleaved_times(candidates, repeats).items()}


def spread(values: list[float], scale: float = 1e3, unit: str = "ms") -> str:
    """'median (min-max) unit' of a list of timings."""
    return (f"{statistics.median(values) * scale:7.2f} {unit} "
            f"({min(values) * scale:.2f}-{max(values) * scale:.2f})")


def ratio_spread(a: list[float], b: list[float]) -> str:
    """Median and range of the per-round ratios a_i / b_i (paired: same round, same machine load)."""
    r = [x / y for x, y in zip(a, b)]
    return f"{statistics.median(r):5.2f}x ({min(r):.2f}-{max(r):.2f})"


LAYERS = (  # (label, substring of the profiled function's file or name), first match wins
    ("the FMU's own Python (a PythonFMU slave)", "/resources/"),
    ("waiting for the workers", "'poll' of 'select.poll'"),
    ("FMI calls through fmpy (reset, setup, init)", "/fmpy/"),
    ("fmi/ runner around the loop", "/cosim_opt/fmi/"),
    ("evaluator (parameters, inputs, metrics)", "/cosim_opt/problem/"),
    ("store commit / lookups (sqlite, json)", "/cosim_opt/campaigns/"),
    ("sqlite3 itself", "sqlite3"),
    ("runner / evaluate_missing", "/cosim_opt/execution/"),
    ("optimiser ask/tell (cosim_opt)", "/cosim_opt/optimisers/"),
    ("optimiser ask/tell (pymoo)", "/pymoo/"),
    ("numpy", "numpy"),
)


def layer_of(filename: str, name: str) -> str:
    if filename.endswith("compiled.py") and name == "run_compiled_loop":
        # the ctypes call into master.c (which calls the FMU) shows as this function's own time
        return "compiled loop call (FMU + master.c)"
    return next((label for label, key in LAYERS if key in f"{filename}:{name}"), "other Python")


def profile_by_layer(profile: Any) -> tuple[dict[str, float], list[tuple[float, str, str]]]:
    """A cProfile.Profile's own time summed by layer (layer_of), and (own time, layer, function) of
    every function."""
    import pstats
    stats = pstats.Stats(profile)
    by_layer: dict[str, float] = {}
    by_function: list[tuple[float, str, str]] = []
    for (filename, line, name), (_, _, tottime, _, _) in stats.stats.items():  # type: ignore[attr-defined]
        layer = layer_of(filename, name)
        by_layer[layer] = by_layer.get(layer, 0.0) + tottime
        by_function.append((tottime, layer, f"{Path(filename).name}:{line}({name})"))
    return by_layer, by_function
