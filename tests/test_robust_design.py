"""Robust design, on a model without an FMU: a robust study's worlds are sampled as stated and
the same for every design (common random numbers), its statistics meet known answers within
their standard errors, a failed sample fails its design with its reason, and every mistake in
[robust] is refused at load with a message that names it."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import integrate, optimize, stats

from cosim_opt.errors import StudyError
from cosim_opt.execution.local import SerialRunner
from cosim_opt.execution.robust import RobustRunner
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.objectives import Constraint, Objective
from cosim_opt.problem.records import Evaluation
from cosim_opt.problem.study import DesignVariable, Simulation, Study
from cosim_opt.problem.study_file import load_study, write_study
from cosim_opt.problem.uncertainty import METHODS, Robustness, Uncertain, sample_seed
from fakes import FakeModel, tunable

# y = a + m + u^2, m ~ N(0, 1), u ~ U(0, 1): mean a + 1/3, variance 1 + 4/45 (Var u^2 = 1/5 - 1/9)
MEAN_AT_0 = 1.0 / 3.0
STD = math.sqrt(1.0 + 4.0 / 45.0)


def q90() -> float:
    """The 90 % quantile of m + u^2: P(m + u^2 <= t) = integral over u of Phi(t - u^2)."""
    def cdf(t: float) -> float:
        return integrate.quad(lambda u: stats.norm.cdf(t - u * u), 0.0, 1.0)[0]
    return optimize.brentq(lambda t: cdf(t) - 0.9, -5.0, 5.0)


def outputs_of(names: tuple[str, ...]) -> dict:
    return {n: dataclasses.replace(v, causality="output", variability="continuous", start=None)
            for n, v in tunable(names, "0").items()}


VARIABLES = {**tunable(("a", "m", "u"), "0.0"), **outputs_of(("y",))}


def analytic(t: np.ndarray, p: dict[str, float], outputs: list[str]) -> np.ndarray:
    return np.full((len(t), len(outputs)), p["a"] + p["m"] + p["u"] ** 2)


UNCERTAIN = (Uncertain("m", "normal", mean=0.0, std=1.0), Uncertain("u", "uniform", low=0.0, high=1.0))


def robust_study(samples: int = 64, method: str = "sobol", seed: int = 1, **robust: object) -> Study:
    return Study("robust", Simulation(0.05, 0.01, 0.01), design_variables=(DesignVariable("a", 0.0, 1.0),),
                 objectives=(Objective("mean", "y", "mean"), Objective("std", "y", "mean", statistic="std"),
                             Objective("q90", "y", "mean", statistic="quantile", q=0.9)),
                 robust=Robustness(samples, method, seed, uncertain=UNCERTAIN, **robust))  # type: ignore[arg-type]


def evaluated(study: Study, X: np.ndarray, law=analytic) -> tuple[list[Evaluation], FakeModel]:
    model = FakeModel(VARIABLES, law)
    runner = RobustRunner(SerialRunner(study, "none.fmu", Evaluator(study, model)), study)
    found: dict[int, Evaluation] = {}
    runner.evaluate(np.asarray(X, dtype=float), found.__setitem__)
    return [found[i] for i in range(len(X))], model


@pytest.mark.parametrize("method", METHODS)
def test_mean_std_and_quantile_meet_the_known_answers_within_three_standard_errors(method):
    (e,), model = evaluated(robust_study(64, method), [[0.25]])
    assert e.ok and len(model.simulated) == 64
    truth = [0.25 + MEAN_AT_0, STD, 0.25 + q90()]
    assert np.all(e.f_se > 0)
    assert np.all(np.abs(e.f - truth) <= 3.0 * e.f_se), (e.f, truth, e.f_se)


def test_sobol_points_miss_the_mean_by_at_most_a_quarter_of_random_points_error():
    def error(method: str, seed: int) -> float:
        drawn = Robustness(256, method, seed, uncertain=UNCERTAIN).drawn()
        return abs(float(np.mean(drawn[:, 0] + drawn[:, 1] ** 2)) - MEAN_AT_0)
    sobol = np.median([error("sobol", seed) for seed in range(20)])
    random = np.median([error("random", seed) for seed in range(20)])
    assert sobol <= 0.25 * random, (sobol, random)


def test_every_design_meets_the_same_worlds_so_two_close_designs_differ_with_far_less_noise():
    # y = a m + u^2 with m ~ N(1, 0.3): the designs a = 1 and 1.01 differ by 0.01 E[m] = 0.01
    def law(t, p, outputs):
        return np.full((len(t), len(outputs)), p["a"] * p["m"] + p["u"] ** 2)
    uncertain = (Uncertain("m", "normal", mean=1.0, std=0.3), Uncertain("u", "uniform", low=0.0, high=1.0))

    def mean(a: float, seed: int) -> float:
        study = dataclasses.replace(robust_study(32, "random", seed), robust=Robustness(32, "random", seed,
                                                                                       uncertain=uncertain))
        return float(evaluated(study, [[a]], law)[0][0].f[0])
    common = [mean(1.01, seed) - mean(1.0, seed) for seed in range(20)]
    independent = [mean(1.01, seed + 1000) - mean(1.0, seed) for seed in range(20)]
    assert np.var(common) * 5.0 <= np.var(independent), (np.var(common), np.var(independent))
    assert abs(np.mean(common) - 0.01) < 0.002


def test_a_rerun_gives_the_same_numbers_and_another_seed_other_ones():
    first, again = evaluated(robust_study(), [[0.5]])[0], evaluated(robust_study(), [[0.5]])[0]
    other = evaluated(robust_study(seed=2), [[0.5]])[0]
    assert first[0].f.tolist() == again[0].f.tolist() and first[0].f.tolist() != other[0].f.tolist()


def test_a_relative_tolerance_scatters_around_the_designs_own_value():
    study = dataclasses.replace(robust_study(8, "lhs"), robust=Robustness(
        8, "lhs", uncertain=(Uncertain("a", "uniform", low=-0.1, high=0.1, relative=True),)))
    _, model = evaluated(study, [[0.5]])
    values = np.array([p["a"] for p in model.simulated])
    assert np.all((values >= 0.45) & (values <= 0.55)) and len(set(values.tolist())) == 8
    # a Latin hypercube: one value in each eighth of the range
    assert sorted(np.floor((values - 0.45) / 0.0125).astype(int).tolist()) == list(range(8))


def test_the_worst_sample_and_the_cvar_take_the_bad_tail_of_the_sense():
    study = dataclasses.replace(robust_study(32), objectives=(
        Objective("worst", "y", "mean", statistic="worst"), Objective("best", "y", "mean", statistic="worst", sense="max"),
        Objective("cvar", "y", "mean", statistic="cvar", q=0.75),
        Objective("robust", "y", "mean", statistic="mean_plus_std", k=2.0)))
    (e,), model = evaluated(study, [[0.0]])
    y = np.array([p["m"] + p["u"] ** 2 for p in model.simulated])
    top = np.sort(y)[-8:]
    np.testing.assert_allclose(e.f, [y.max(), y.min(), top.mean(), y.mean() + 2.0 * y.std(ddof=1)])


def test_a_chance_constraint_counts_the_samples_outside_its_bound_with_a_wilson_error():
    study = dataclasses.replace(robust_study(64), constraints=(
        Constraint("tail", "y", "mean", upper=1.0, statistic="probability", max_probability=0.1),))
    (e,), model = evaluated(study, [[0.0]])
    p = np.mean([p["m"] + p["u"] ** 2 > 1.0 for p in model.simulated])
    assert e.c[0] == p and e.g[0] == pytest.approx((p - 0.1) / 0.1)
    assert e.feasible == (p <= 0.1) and 0 < e.c_se[0] < 0.1


def test_an_iso8608_road_is_drawn_afresh_for_every_sample_and_its_wheels_share_it():
    from cosim_opt.problem.signals import Input
    seen = []

    def law(t, p, outputs):
        return np.full((len(t), len(outputs)), 1.0)
    study = dataclasses.replace(robust_study(4, "random"), inputs=(
        Input("front", "iso8608", iso_class="C", speed_m_s=20.0, seed=5),
        Input("rear", "iso8608", iso_class="C", speed_m_s=20.0, seed=5, position_m=0.0)),
        robust=Robustness(4, "random", seeds=("front", "rear")))
    variables = {**VARIABLES, **{n: dataclasses.replace(v, causality="input") for n, v in outputs_of(("front", "rear")).items()}}
    model = FakeModel(variables, law)
    original = model.simulate

    def simulate(**kwargs):
        seen.append(kwargs["inputs"])
        return original(**kwargs)
    model.simulate = simulate  # type: ignore[method-assign]
    runner = RobustRunner(SerialRunner(study, "none.fmu", Evaluator(study, model)), study)
    runner.evaluate(np.array([[0.5]]), lambda i, e: None)
    fronts = [inputs["front"] for inputs in seen]
    assert all(np.array_equal(inputs["front"], inputs["rear"]) for inputs in seen)  # one road under both wheels
    assert len({f.tobytes() for f in fronts}) == 4  # a fresh realisation per sample
    assert sample_seed(study.robust, 0, 5) != sample_seed(study.robust, 1, 5)


def test_a_failed_sample_fails_its_design_with_the_samples_number_and_reason():
    def law(t, p, outputs):
        return np.full((len(t), len(outputs)), np.nan if p["m"] > 1.5 else p["m"])
    (e,), model = evaluated(robust_study(32), [[0.5]], law)
    assert not e.ok and len(model.simulated) == 32  # its other samples were simulated (and journaled)
    first = next(s for s, p in enumerate(model.simulated) if p["m"] > 1.5)
    assert e.error == f"sample {first + 1} of 32: objective mean is nan: the simulation overflowed"


# -- the study file ------------------------------------------------------------------------
FILE = """name = "r"
[simulation]
stop_time_s = 0.05
[[design_variables]]
parameter = "a"
low = 0.0
high = 1.0
[[objectives]]
name = "J"
output = "y"
metric = "mean"
{objective}
[robust]
{robust}
[[robust.uncertain]]
parameter = "m"
distribution = "normal"
mean = 0.0
std = 1.0
{uncertain}
"""


def study_text(tmp_path, objective: str = 'statistic = "quantile"\nq = 0.95', robust: str = "", uncertain: str = ""):
    path = tmp_path / "r.toml"
    path.write_text(FILE.format(objective=objective, robust=robust, uncertain=uncertain))
    return path


def test_a_robust_study_file_reads_back_equal(tmp_path):
    study = load_study(study_text(tmp_path, robust='method = "lhs"\nseed = 7', uncertain=(
        '[[robust.uncertain]]\nparameter = "a"\ndistribution = "triangular"\nlow = -0.1\nmode = 0.0\nhigh = 0.2\n'
        'relative = true')))
    assert study.robust == Robustness(32, "lhs", 7, (), (Uncertain("m", "normal", mean=0.0, std=1.0),
                                                       Uncertain("a", "triangular", low=-0.1, mode=0.0, high=0.2,
                                                                 relative=True)))
    assert study.objectives[0].statistic == "quantile" and study.objectives[0].q == 0.95
    write_study(study, tmp_path / "again.toml")
    assert load_study(tmp_path / "again.toml") == study


@pytest.mark.parametrize("robust, uncertain, objective, message", [
    ("samples = 1", "", "", "samples = 1: a statistic needs at least 2 samples"),
    ("samples = 48", "", "", "Sobol' points are balanced in powers of 2 only; use samples = 32 or 64"),
    ('method = "halton"', "", "", "method = 'halton' must be one of sobol, lhs, random"),
    ('seeds = ["road"]', "", "", "seeds names \"road\", but the study's [road] is no iso8608 road"),
    ('seeds = ["wind"]', "", "", "seeds names 'wind', which no iso8608 signal feeds"),
    ("", '[[robust.uncertain]]\nparameter = "k"\ndistribution = "gauss"', "", "distribution = 'gauss' must be one of"),
    ("", '[[robust.uncertain]]\nparameter = "k"\ndistribution = "uniform"\nlow = 1.0', "", "uniform needs high"),
    ("", '[[robust.uncertain]]\nparameter = "k"\ndistribution = "uniform"\nlow = 1.0\nhigh = 1.0', "",
     "low = 1.0 must be below high = 1.0"),
    ("", '[[robust.uncertain]]\nparameter = "k"\ndistribution = "normal"\nmean = 1.0\nstd = 0.0', "",
     "std = 0.0 must be positive"),
    ("", '[[robust.uncertain]]\nparameter = "k"\ndistribution = "triangular"\nlow = 0.0\nmode = 2.0\nhigh = 1.0',
     "", "mode = 2.0 must lie within [low, high]"),
    ("", '[[robust.uncertain]]\nparameter = "k"\ndistribution = "normal"\nmean = 1.0\nstd = 1.0\nlow = 0.0', "",
     "normal takes no low"),
    ("", '[[robust.uncertain]]\nparameter = "k"\ndistribution = "normal"\nmean = 1.0\nsdt = 1.0', "",
     "unknown key 'sdt'"),
    ("", '[[robust.uncertain]]\nparameter = "a"\ndistribution = "normal"\nmean = 0.5\nstd = 0.1', "",
     "a is a design variable: an absolute distribution would replace the optimiser's value"),
    ("", '[[robust.uncertain]]\nparameter = "m"\ndistribution = "uniform"\nlow = 0.0\nhigh = 1.0', "",
     "m scatters twice in a load case"),
    ("", "", 'statistic = "median"', "statistic = 'median' must be one of mean, std"),
    ("", "", 'statistic = "quantile"', "statistic = 'quantile' needs q, a probability in (0, 1)"),
    ("", "", 'statistic = "mean"\nk = 3.0', "k = 3.0 is for statistic = \"mean_plus_std\""),
    ("", "", 'statistic = "probability"', "statistic = 'probability' must be one of mean"),
])
def test_every_mistake_in_a_robust_study_is_refused_at_load_naming_it(tmp_path, robust, uncertain, objective, message):
    with pytest.raises(StudyError) as raised:
        load_study(study_text(tmp_path, objective or 'statistic = "mean"', robust, uncertain))
    assert message in str(raised.value), str(raised.value)


def test_a_chance_constraint_needs_its_probability_and_a_study_without_robust_takes_no_statistic(tmp_path):
    path = study_text(tmp_path)
    text = path.read_text() + ('[[constraints]]\nname = "lift"\noutput = "y"\nlower = 0.0\n'
                               'statistic = "probability"\nmax_probability = 1.5\n')
    path.write_text(text)
    with pytest.raises(StudyError, match=r"needs max_probability in \(0, 1\), not 1.5"):
        load_study(path)
    path.write_text(FILE.split("[robust]")[0].format(objective='statistic = "std"'))
    with pytest.raises(StudyError, match=r"statistic = 'std' needs a \[robust\] table"):
        load_study(path)


def test_an_uncertain_parameter_the_fmu_lacks_or_without_a_nominal_is_refused_before_anything_runs():
    from cosim_opt.problem.robust_checks import robust_fmu_problems
    variables = {**VARIABLES, "n": dataclasses.replace(VARIABLES["m"], name="n", start=None)}
    study = dataclasses.replace(robust_study(), robust=Robustness(32, uncertain=(
        Uncertain("mass", "normal", mean=1.0, std=0.1), Uncertain("n", "uniform", low=-0.1, high=0.1, relative=True))))
    problems = robust_fmu_problems(study, variables, "car.fmu")
    assert "car.fmu has no variable 'mass'" in problems[0]
    assert "relative, but it has no nominal" in problems[1] and "[fixed_parameters]" in problems[1]


class StreamingRunner(SerialRunner):
    """A runner that streams (as local worker processes do): asks for 3 rows whenever it has
    room, and finishes them last first."""

    def stream(self, propose, on_result, keep_responses=False, settle=None):
        given, flight = 0, []
        while True:
            rows = np.asarray(propose(3), dtype=float)
            flight += [(given + i, row) for i, row in enumerate(rows)]
            given += len(rows)
            if not flight:
                return
            n, row = flight.pop()
            on_result(n, self.evaluator.evaluate(row, "w"))


def test_a_streaming_runner_streams_the_samples_and_tells_each_design_once_as_a_batch_would():
    study = robust_study(8)
    designs = [np.array([[0.1], [0.2]]), np.array([[0.3]]), np.empty((0, 1))]
    runner = RobustRunner(StreamingRunner(study, "none.fmu", Evaluator(study, FakeModel(VARIABLES, analytic))), study)
    told: dict[int, Evaluation] = {}

    def on_result(i, e):
        assert i not in told
        told[i] = e
    runner.stream(lambda room: designs.pop(0) if designs else np.empty((0, 1)), on_result)
    batch = evaluated(study, [[0.1], [0.2], [0.3]])[0]
    assert sorted(told) == [0, 1, 2] and runner.simulated == 24
    assert [told[i].f.tolist() for i in range(3)] == [e.f.tolist() for e in batch]


def test_an_uncertain_parameter_of_one_load_case_scatters_there_only():
    from cosim_opt.problem.study import LoadCase
    base = robust_study(4, "lhs")
    cases = (LoadCase("rough", None, base.simulation), LoadCase("smooth", None, base.simulation))
    study = dataclasses.replace(base, load_cases=cases, robust=Robustness(4, "lhs", uncertain=(
        Uncertain("m", "normal", mean=0.0, std=1.0, load_cases=("rough",)),)))
    _, model = evaluated(study, [[0.5]])
    rough, smooth = model.simulated[0::2], model.simulated[1::2]
    assert len({p["m"] for p in rough}) == 4 and all("m" not in p for p in smooth)


def test_each_distribution_maps_the_unit_points_through_its_scipy_ppf():
    from cosim_opt.problem.uncertainty import unit_points
    entries = (Uncertain("a", "truncnormal", mean=1.0, std=1.0, low=0.5, high=1.2),
               Uncertain("b", "lognormal", median=1.0, sigma=0.1, relative=True),
               Uncertain("c", "triangular", low=-0.1, mode=0.05, high=0.1, relative=True))
    robust = Robustness(16, "lhs", 3, uncertain=entries)
    u = unit_points(16, "lhs", 3, 3)
    drawn = robust.drawn()
    np.testing.assert_allclose(drawn[:, 0], stats.truncnorm(-0.5, 0.2, loc=1.0, scale=1.0).ppf(u[:, 0]))
    np.testing.assert_allclose(drawn[:, 1], stats.lognorm(s=0.1, scale=1.0).ppf(u[:, 1]))
    assert np.all((drawn[:, 0] >= 0.5) & (drawn[:, 0] <= 1.2))
    # relative: a lognormal is a factor on the nominal, the others a deviation
    assert entries[1].value(1.1, lambda name: 2.0) == pytest.approx(2.2)
    assert entries[2].value(0.05, lambda name: 2.0) == pytest.approx(2.1)
