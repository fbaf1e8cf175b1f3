"""The checks of a robust study ([robust], its [[robust.uncertain]] entries, the statistics of its
objectives and constraints): on the study alone (`robust_problems`, at load) and against the
FMU's variables (`robust_fmu_problems`). Each returns its problems as lines."""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from cosim_opt.fmi.model import Variable
from cosim_opt.problem.names import suggest
from cosim_opt.problem.objectives import Constraint, Item, Objective
from cosim_opt.problem.signals import realisation, road_signals
from cosim_opt.problem.statistics import PROBABILITY, STATISTICS
from cosim_opt.problem.study import Study
from cosim_opt.problem.uncertainty import DISTRIBUTIONS, METHODS, ROAD, Uncertain

_NUMBERS = ("mean", "std", "low", "high", "mode", "median", "sigma")
# samples per design: each design's worlds are drawn (and bootstrapped: 1000 resamples of N) in
# memory, so 2**16 (a 0.5 GB bootstrap) is the most a design's statistics are computed from
MAX_SAMPLES = 2 ** 16


def robust_problems(study: Study) -> list[str]:
    """What is wrong with a study's robustness, without the FMU."""
    items: list[Item] = [*study.objectives, *study.constraints]
    robust = study.robust
    if robust is None:
        return [f"{item.KIND} {item.name}: statistic = {item.statistic!r} needs a [robust] table (the samples "
                "it is a statistic of)" for item in items if item.statistic is not None]
    p = [f"{item.KIND} {item.name}: {problem}" for item in items for problem in _statistic_problems(item)]
    if robust.samples < 2:
        p.append(f"[robust] samples = {robust.samples}: a statistic needs at least 2 samples")
    elif robust.samples > MAX_SAMPLES:
        p.append(f"[robust] samples = {robust.samples}: at most {MAX_SAMPLES} per design (their draws and the "
                 "bootstrap of the statistics are held in memory; every design is simulated that many times)")
    if robust.seed < 0:
        p.append(f"[robust] seed = {robust.seed} must be a whole number >= 0 (numpy's SeedSequence)")
    if robust.method not in METHODS:
        p.append(f"[robust] method = {robust.method!r} must be one of {', '.join(METHODS)}{suggest(robust.method, METHODS)}")
    elif robust.method == "sobol" and 2 <= robust.samples <= MAX_SAMPLES and robust.samples & (robust.samples - 1):
        below = 1 << (robust.samples.bit_length() - 1)
        p.append(f"[robust] samples = {robust.samples} with method = \"sobol\": Sobol' points are balanced in "
                 f"powers of 2 only; use samples = {below} or {2 * below}, or method = \"lhs\"")
    cases = [case.name for case in study.cases()]
    names = {dv.parameter for dv in study.design_variables}
    for n, entry in enumerate(robust.uncertain):
        where = f"[[robust.uncertain]] #{n + 1} ({entry.parameter})"
        p += [f"{where}: {problem}" for problem in uncertain_problems(entry)]
        if entry.parameter in names and not entry.relative:
            p.append(f"{where}: {entry.parameter} is a design variable: an absolute distribution would replace the "
                     "optimiser's value; give its scatter relative to the design (relative = true)")
        elif entry.parameter in study.fixed_parameters and not entry.relative:
            p.append(f"{where}: {entry.parameter} is a fixed parameter: an absolute distribution would replace its "
                     "value in [fixed_parameters]; give its scatter relative to it (relative = true), or drop it there")
        p += [f"{where}: load_cases names {c!r}, which the study does not have{suggest(c, cases)}"
              for c in entry.load_cases if study.load_cases and c not in cases]
        if entry.load_cases and not study.load_cases:
            p.append(f"{where}: load_cases needs the study's [[load_cases]]")
        for other in robust.uncertain[:n]:
            if other.parameter == entry.parameter and (not other.load_cases or not entry.load_cases
                                                       or set(other.load_cases) & set(entry.load_cases)):
                p.append(f"{where}: {entry.parameter} scatters twice in a load case: give it one entry (or one "
                         "per load case, with load_cases)")
                break
    iso = {s.input for case in study.cases() for s in case.signals() if s.signal == "iso8608"}
    wheels = {s.input for case in study.cases() for s in road_signals(case.road) if s.signal == "iso8608"}
    road = bool(wheels)
    for name in robust.seeds:
        if name in wheels:
            p.append(f"[robust] seeds names {name!r}, one wheel of the [road]: give \"road\" (its wheels share one "
                     "realisation; drawing one wheel's afresh would part it from the other's)")
        elif name == ROAD and not road:
            p.append("[robust] seeds names \"road\", but the study's [road] is no iso8608 road (kind = \"iso8608\")")
        elif name != ROAD and name not in iso:
            p.append(f"[robust] seeds names {name!r}, which no iso8608 signal feeds: give \"road\" or the input of "
                     f"an [[inputs]] entry with signal = \"iso8608\"{suggest(name, sorted(iso))}")
    shared: dict[tuple[object, ...], set[str]] = {}  # the [[inputs]] that see one realisation (signals.realisation)
    for case in study.cases():
        for s in case.inputs:
            if s.signal == "iso8608":
                shared.setdefault(realisation(s), set()).add(s.input)
    for road_inputs in shared.values():
        named = road_inputs & set(robust.seeds)
        if named and named != road_inputs:
            unnamed = ", ".join(sorted(road_inputs - named))
            p.append(f"[robust] seeds names {', '.join(sorted(named))} but not {unnamed}, "
                     "which sees the same realisation (the same class, seed, track, speed and length): name them all, "
                     "or a world would part them")
    if not robust.uncertain and not robust.seeds:
        p.append("[robust] varies nothing: give [[robust.uncertain]] entries or seeds")
    return p


def uncertain_problems(entry: Uncertain) -> list[str]:
    """One entry's distribution: known, its parameters given (and no others), and sound."""
    if entry.distribution not in DISTRIBUTIONS:
        return [f"distribution = {entry.distribution!r} must be one of {', '.join(DISTRIBUTIONS)}"
                f"{suggest(entry.distribution, DISTRIBUTIONS)}"]
    takes = DISTRIBUTIONS[entry.distribution]
    p = [f"{entry.distribution} needs {key}" for key in takes if getattr(entry, key) is None]
    p += [f"{entry.distribution} takes no {key} (it takes {', '.join(takes)})" for key in _NUMBERS
          if key not in takes and getattr(entry, key) is not None]
    if not isinstance(entry.relative, bool):
        p.append(f"relative = {entry.relative!r} must be true or false")
    given = {key: getattr(entry, key) for key in takes}
    if p or any(not math.isfinite(v) for v in given.values()):
        return p or [f"{key} = {v} must be a finite number" for key, v in given.items() if not math.isfinite(v)]
    for key in ("std", "sigma", "median"):
        if key in given and given[key] <= 0:
            p.append(f"{key} = {given[key]} must be positive")
    if "low" in given and given["low"] >= given["high"]:
        p.append(f"low = {given['low']} must be below high = {given['high']}")
    elif "mode" in given and not given["low"] <= given["mode"] <= given["high"]:
        p.append(f"mode = {given['mode']} must lie within [low, high] = [{given['low']}, {given['high']}]")
    if entry.relative and entry.distribution != "lognormal" and "low" in given and given["low"] <= -1:
        p.append(f"low = {given['low']}: a relative deviation of -1 or less makes the parameter zero or negative")
    elif entry.relative and entry.distribution == "normal" and not p:
        lowest = float(entry.frozen().ppf(np.finfo(float).eps))  # the lowest a world draws (uncertainty.unit_points)
        if lowest <= -1:
            p.append(f"a relative deviation reaches {lowest:.3g} in some world, which makes the parameter zero or "
                     "negative: a smaller std, or a truncnormal (low > -1) or a lognormal")
    return p


def _statistic_problems(item: Item) -> list[str]:
    name = item.statistic or "mean"
    chance = isinstance(item, Constraint) and name == PROBABILITY
    if not chance and name not in STATISTICS:
        known = (*STATISTICS, PROBABILITY) if isinstance(item, Constraint) else STATISTICS
        extra = " (a chance constraint, on a constraint only)" if name == PROBABILITY else ""
        return [f"statistic = {name!r} must be one of {', '.join(known)}{extra}{suggest(name, known)}"]
    p = []
    if name in ("quantile", "cvar") and (item.q is None or not 0.0 < item.q < 1.0):
        p.append(f"statistic = {name!r} needs q, a probability in (0, 1) (e.g. q = 0.95), not {item.q}")
    if item.q is not None and name not in ("quantile", "cvar"):
        p.append(f"q is for statistic = \"quantile\" or \"cvar\", not {name!r}")
    if item.k is not None and (name != "mean_plus_std" or not math.isfinite(item.k) or item.k < 0):
        p.append(f"k = {item.k} is for statistic = \"mean_plus_std\" and a number >= 0")
    if isinstance(item, Constraint):
        limit = item.max_probability
        if chance and (limit is None or not 0.0 < limit < 1.0):
            p.append(f"statistic = \"probability\" needs max_probability in (0, 1), not {limit}")
        if limit is not None and not chance:
            p.append("max_probability is for statistic = \"probability\" (a chance constraint)")
        two_sided = item.lower is not None and item.upper is not None
        if two_sided and name in ("quantile", "worst", "cvar", "mean_plus_std"):
            p.append(f"statistic = {name!r} takes the bad tail beyond one bound: give lower or upper, not both "
                     "(or statistic = \"probability\")")
    elif isinstance(item, Objective) and item.sense not in ("min", "max"):
        return []  # reported with the objective's sense
    return p


def robust_fmu_problems(study: Study, variables: Mapping[str, Variable], fmu_name: str) -> list[str]:
    """Each uncertain parameter against the FMU: a variable it has, which a start value can set, and
    a relative one's nominal (a design variable's, a fixed parameter's, or the FMU's start)."""
    if study.robust is None:
        return []
    p = []
    given = {*(dv.parameter for dv in study.design_variables), *study.fixed_parameters}
    drawn = study.robust.drawn() if not robust_problems(study) else None  # robust_problems: samples bounded
    for j, entry in enumerate(study.robust.uncertain):
        where = f"[[robust.uncertain]] {entry.parameter}"
        v = variables.get(entry.parameter)
        if v is None:
            candidates = [n for n, var in variables.items() if var.causality == "parameter"]
            p.append(f"{where}: {fmu_name} has no variable '{entry.parameter}'{suggest(entry.parameter, candidates)}")
        elif v.type not in ("Real", "Float64", "Float32"):
            p.append(f"{where}: '{entry.parameter}' is {v.type} in {fmu_name}: only a real parameter scatters")
        elif v.variability == "constant":
            p.append(f"{where}: '{entry.parameter}' is a constant in {fmu_name}: no start value can set it")
        elif v.causality not in ("parameter", "local", "output") or (
                v.causality != "parameter" and v.initial != "exact"):
            p.append(f"{where}: '{entry.parameter}' is {v.causality!r} in {fmu_name}, not a parameter")
        elif entry.relative and entry.parameter not in given and not v.start:
            p.append(f"{where}: relative, but it has no nominal: it is no design variable or fixed parameter "
                     f"and {fmu_name} gives it no start value; add it to [fixed_parameters]")
        elif entry.relative and _zero(study.fixed_parameters.get(entry.parameter, v.start)) \
                and entry.parameter not in {dv.parameter for dv in study.design_variables}:
            p.append(f"{where}: relative to a nominal of 0, so it never scatters (0 x (1 + d) = 0); give it an "
                     "absolute distribution (relative = false) or a non-zero nominal in [fixed_parameters]")
        elif drawn is not None:
            p += [f"{where}: {problem}" for problem in _range_problems(study, entry, drawn[:, j], v, fmu_name)]
    return p


def _zero(nominal: object) -> bool:
    """Whether a fixed value or start value (a string in a model description) is zero."""
    try:
        return float(nominal) == 0.0  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return False


def _range_problems(study: Study, entry: Uncertain, drawn: np.ndarray, v: Variable, fmu_name: str) -> list[str]:
    """The worlds' values of an entry beyond the FMU variable's declared min or max (those worlds
    would fail every design): a relative one's at each end of its design variable's range."""
    dv = next((dv for dv in study.design_variables if dv.parameter == entry.parameter), None)
    if not entry.relative:
        nominals = [0.0]
    elif dv is not None:
        nominals = [dv.low, dv.high]
    else:
        try:
            nominals = [float(study.fixed_parameters.get(entry.parameter, v.start))]  # type: ignore[arg-type]
        except (TypeError, ValueError):
            return []
    values = np.concatenate([[entry.value(float(d), lambda _: nominal) for d in (drawn.min(), drawn.max())]
                             for nominal in nominals])
    lowest, highest = float(values.min()), float(values.max())
    p = []
    if v.min is not None and lowest < float(v.min):
        p.append(f"some world sets it to {lowest:.6g}, below its declared min {v.min} in {fmu_name}: the "
                 "simulations there would fail; narrow the distribution (or a truncnormal within the range)")
    if v.max is not None and highest > float(v.max):
        p.append(f"some world sets it to {highest:.6g}, above its declared max {v.max} in {fmu_name}: the "
                 "simulations there would fail; narrow the distribution (or a truncnormal within the range)")
    return p
