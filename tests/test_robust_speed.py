"""A robust design's speed tricks give the straightforward path's numbers, bit for bit: the
bootstrap's resamples drawn once per sample count, a load case's values computed without their
(unreported) standard errors, a design's stored samples served by design, and the input
series of a world built once for all designs (benchmarks/bench_robust.py measures the cost)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cosim_opt.execution.local import SerialRunner
from cosim_opt.execution.robust import MemorySamples, RobustRunner
from cosim_opt.problem import signals, statistics
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.objectives import Constraint, Objective
from cosim_opt.problem.records import Evaluation
from cosim_opt.problem.signals import Road
from cosim_opt.problem.study import DesignVariable, LoadCase, Simulation, Study
from cosim_opt.problem.uncertainty import Robustness, Uncertain
from fakes import FakeModel, tunable

SAMPLES = 16
OBJECTIVES = (Objective("mean", "y", "mean"), Objective("std", "y", "mean", statistic="std"),
              Objective("mps", "y", "mean", statistic="mean_plus_std", k=1.5),
              Objective("q90", "y", "mean", statistic="quantile", q=0.9),
              Objective("q10_of_max", "y", "mean", statistic="quantile", q=0.9, sense="max"),
              Objective("worst", "y", "mean", statistic="worst"),
              Objective("cvar", "y", "mean", statistic="cvar", q=0.75))
CONSTRAINTS = (Constraint("chance", "y", "mean", upper=1.2, statistic="probability", max_probability=0.2),
               Constraint("tail", "y", "mean", lower=-0.5, statistic="quantile", q=0.95))


def outputs_of(names: tuple[str, ...]) -> dict:
    return {n: dataclasses.replace(v, causality="output", variability="continuous", start=None)
            for n, v in tunable(names, "0").items()}


VARIABLES = {**tunable(("a", "m", "u", "zf", "zr"), "0.0"), **outputs_of(("y",))}


def law(t: np.ndarray, p: dict[str, float], outputs: list[str]) -> np.ndarray:
    return np.full((len(t), len(outputs)), p["a"] + p["m"] + p["u"] ** 2)


def study(load_cases: tuple[LoadCase, ...] = ()) -> Study:
    return Study("speed", Simulation(0.05, 0.01, 0.01), design_variables=(DesignVariable("a", 0.0, 1.0),),
                 objectives=OBJECTIVES, constraints=CONSTRAINTS, load_cases=load_cases,
                 robust=Robustness(SAMPLES, "lhs", 3, uncertain=(
                     Uncertain("m", "normal", mean=0.0, std=0.5), Uncertain("u", "uniform", low=0.0, high=1.0))))


def straightforward(values: np.ndarray, item) -> tuple[float, float]:
    """A statistic and its error as the module's docstring states them, computed the plain way."""
    v, n, name = np.asarray(values, dtype=float), len(values), item.statistic or "mean"
    high = not (isinstance(item, Objective) and item.sense == "max") and not (
        isinstance(item, Constraint) and item.lower is not None and item.upper is None)
    if name == "probability":
        p = float(np.mean(v > item.upper))
        return p, statistics.wilson_error(p, n)
    s = float(np.std(v, ddof=1))

    def of(w: np.ndarray) -> float:
        if name == "mean":
            return float(np.mean(w))
        if name == "std":
            return float(np.std(w, ddof=1))
        if name == "mean_plus_std":
            return float(np.mean(w) + item.k * np.std(w, ddof=1))
        worst_last = sorted(w) if high else sorted(w, reverse=True)
        if name == "worst":
            return float(worst_last[-1])
        if name == "quantile":
            return float(np.quantile(w, item.q if high else 1.0 - item.q))
        return float(np.mean(worst_last[-math.ceil((1.0 - item.q) * n - 1e-9):]))
    if name == "mean":
        return of(v), s / math.sqrt(n)
    if name == "std":
        return of(v), s / math.sqrt(2.0 * (n - 1))
    if name == "mean_plus_std":
        return of(v), s * math.sqrt(1.0 / n + item.k ** 2 / (2.0 * (n - 1)))
    resamples = np.random.default_rng(1).integers(0, n, size=(1000, n))  # drawn afresh, as before
    return of(v), float(np.std([of(v[r]) for r in resamples], ddof=1))


def evaluations(s: Study, X: list[list[float]], journal: MemorySamples | None = None
                ) -> tuple[list[Evaluation], FakeModel]:
    model = FakeModel(VARIABLES, law)
    runner = RobustRunner(SerialRunner(s, "none.fmu", Evaluator(s, model)), s, journal)
    found: dict[int, Evaluation] = {}
    runner.evaluate(np.asarray(X, dtype=float), found.__setitem__)
    return [found[i] for i in range(len(X))], model


def sample_values(journal: MemorySamples, x: float, case: str | None = None) -> np.ndarray:
    """The y metric of each of design x's samples, in sample order (in a load case: its value there)."""
    rows = sorted((e for e in journal.rows.values() if e.x[0] == x), key=lambda e: e.x[-1])
    assert len(rows) == SAMPLES
    return np.array([e.f[0] if case is None else e.cases[case]["mean"] for e in rows])


def test_every_statistic_and_its_error_is_the_straightforward_computation_bit_for_bit():
    s, journal = study(), MemorySamples()
    (e,), _ = evaluations(s, [[0.3]], journal)
    y = sample_values(journal, 0.3)
    expected_f = [straightforward(y, o) for o in s.objectives]
    expected_c = [straightforward(y, k) for k in s.constraints]
    assert e.f.tolist() == [v for v, _ in expected_f] and e.f_se.tolist() == [se for _, se in expected_f]
    assert e.c.tolist() == [v for v, _ in expected_c] and e.c_se.tolist() == [se for _, se in expected_c]


def test_a_load_cases_values_are_its_statistics_computed_without_their_unreported_errors(monkeypatch):
    cases = (LoadCase("smooth", None, Simulation(0.05, 0.01, 0.01)), LoadCase("rough", None, Simulation(0.03, 0.01, 0.01)))
    s, journal = study(cases), MemorySamples()
    (e,), _ = evaluations(s, [[0.3]], journal)
    for case in ("smooth", "rough"):
        y = sample_values(journal, 0.3, case)  # every item measures y's mean: one value per sample
        assert e.cases[case] == {i.name: straightforward(y, i)[0] for i in [*s.objectives, *s.constraints]}
    errors = []
    real = statistics.standard_error
    monkeypatch.setattr(statistics, "standard_error", lambda v, item: errors.append(item.name) or real(v, item))
    evaluations(s, [[0.6]])
    # one error per objective and constraint of the design (not again for each load case's values)
    assert sorted(errors) == sorted(i.name for i in [*s.objectives, *s.constraints] if i.statistic != "probability")


def test_the_bootstrap_draws_its_resamples_once_per_sample_count_and_they_are_default_rng_1s():
    statistics.bootstrap_resamples.cache_clear()
    first = statistics.bootstrap_resamples(SAMPLES)
    assert first is statistics.bootstrap_resamples(SAMPLES)
    assert np.array_equal(first, np.random.default_rng(1).integers(0, SAMPLES, size=(1000, SAMPLES)))
    with pytest.raises(ValueError):
        first[0, 0] = 0  # shared by every design: nobody may change it


def test_designs_whose_samples_are_partly_stored_simulate_only_the_others_and_end_on_the_same_numbers():
    s, X = study(), [[0.1], [0.4], [0.7]]
    fresh, _ = evaluations(s, X)
    journal, kept = MemorySamples(), MemorySamples()
    evaluations(s, X, kept)
    for i, row in enumerate(kept.rows):  # a killed run: some samples of each design stored
        if i % 3:
            journal.rows[row] = kept.rows[row]
    resumed, model = evaluations(s, X, journal)
    assert len(model.simulated) == sum(1 for i in range(len(X) * SAMPLES) if i % 3 == 0)
    for a, b in zip(fresh, resumed):
        assert a.f.tolist() == b.f.tolist() and a.f_se.tolist() == b.f_se.tolist() and a.c.tolist() == b.c.tolist()


def test_a_worlds_input_series_is_built_once_for_every_design_when_nothing_moves_the_wheels(monkeypatch):
    road = Road(kind="double_bump", amplitude_m=0.05, speed_m_s=10.0, wheelbase_m=0.02, front_input="zf",
                rear_input="zr")
    s = dataclasses.replace(study(), road=road)
    built = []
    real = signals.fmu_inputs
    monkeypatch.setattr(signals, "fmu_inputs", lambda *a, **k: built.append(1) or real(*a, **k))
    evaluations(s, [[0.1], [0.5], [0.9]])
    assert len(built) == 1  # the mass and the tyres scatter; the road under the wheels does not


def test_a_samples_evaluation_is_the_plain_simulation_of_its_worlds_parameters_recorded_under_its_row():
    s = study()
    evaluator = Evaluator(s, FakeModel(VARIABLES, law))
    x = np.array([0.4])
    for sample in (0, 7, SAMPLES - 1):
        row = np.append(x, float(sample))
        e = evaluator.evaluate(row, "w")
        plain = evaluator.evaluate(x, "w", evaluator.sample_parameters(x, sample))
        assert e.x.tolist() == row.tolist() and plain.x.tolist() == x.tolist() and e.x is not row
        assert (e.f.tolist(), e.c.tolist(), e.g.tolist(), e.cases) == (plain.f.tolist(), plain.c.tolist(),
                                                                       plain.g.tolist(), plain.cases)
    failing = Evaluator(s, FakeModel(VARIABLES, lambda t, p, o: np.full((len(t), len(o)), np.inf)))
    failed = failing.evaluate(np.append(x, 3.0))
    assert not failed.ok and failed.x.tolist() == [0.4, 3.0]
