"""A robust study as a hostile user writes it: every mistake that would exhaust the memory,
crash in numpy, part a road's wheels, scatter what a start value cannot set, or scatter nothing
at all is refused at load with a message naming it and how to mend it."""
from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pytest

from cosim_opt.campaigns import optimisation, simulation
from cosim_opt.errors import StudyError
from cosim_opt.problem.robust_checks import robust_fmu_problems
from cosim_opt.problem.study import LoadCase
from cosim_opt.problem.study_file import load_study
from cosim_opt.problem.uncertainty import Robustness, Uncertain
from test_robust_campaigns import SETTINGS, STUDY, Kill, models  # noqa: F401 (models: a fixture)
from test_robust_design import VARIABLES, robust_study, study_text

ROAD = """[road]
kind = "iso8608"
iso_class = "C"
speed_m_s = 20.0
wheelbase_m = 2.5
front_input = "zf"
rear_input = "zr"
"""


@pytest.mark.parametrize("robust, message", [
    # 10**9 samples would draw (and bootstrap) gigabytes before the first simulation
    ('samples = 1000000000\nmethod = "lhs"', "samples = 1000000000: at most 65536 per design"),
    ("samples = 1073741824", "samples = 1073741824: at most 65536 per design"),
    ("samples = 100000", "samples = 100000: at most 65536 per design"),
    ("seed = -3", "seed = -3 must be a whole number >= 0"),  # numpy's SeedSequence raised
])
def test_samples_beyond_memory_and_a_negative_seed_are_refused_at_load(tmp_path, robust, message):
    with pytest.raises(StudyError) as raised:
        load_study(study_text(tmp_path, 'statistic = "mean"', robust))
    assert message in str(raised.value), str(raised.value)
    assert "131072" not in str(raised.value)  # no advice beyond the limit (Sobol's next power of 2)


def test_seeds_naming_one_wheel_of_the_road_is_refused_for_it_would_part_the_wheels(tmp_path):
    path = study_text(tmp_path, 'statistic = "mean"', 'seeds = ["zf"]')
    name, rest = path.read_text().split("\n", 1)
    path.write_text(f"{name}\n{ROAD}{rest}")
    with pytest.raises(StudyError, match="seeds names 'zf', one wheel of the \\[road\\]: give \"road\""):
        load_study(path)
    path.write_text(path.read_text().replace('seeds = ["zf"]', 'seeds = ["road"]'))
    assert load_study(path).robust.seeds == ("road",)


def test_a_relative_normal_that_reaches_a_negative_parameter_is_refused(tmp_path):
    uncertain = '[[robust.uncertain]]\nparameter = "a"\ndistribution = "normal"\nmean = 0.0\nstd = {}\nrelative = true'
    with pytest.raises(StudyError, match="a relative deviation reaches -[0-9.]+ in some world"):
        load_study(study_text(tmp_path, 'statistic = "mean"', "", uncertain.format(0.5)))
    assert load_study(study_text(tmp_path, 'statistic = "mean"', "", uncertain.format(0.05))).robust


def test_an_input_a_constant_and_a_relative_scatter_of_a_zero_nominal_are_refused():
    variables = {**VARIABLES,
                 "z": dataclasses.replace(VARIABLES["m"], name="z", causality="input", initial="exact"),
                 "g": dataclasses.replace(VARIABLES["m"], name="g", variability="constant", initial="exact"),
                 "c": dataclasses.replace(VARIABLES["m"], name="c", start="0"),
                 "d": dataclasses.replace(VARIABLES["m"], name="d", start="2.0")}
    study = dataclasses.replace(robust_study(), fixed_parameters={"d": 0.0}, robust=Robustness(32, uncertain=(
        Uncertain("z", "uniform", low=-0.1, high=0.1), Uncertain("g", "uniform", low=0.0, high=1.0),
        Uncertain("c", "uniform", low=-0.1, high=0.1, relative=True),
        Uncertain("d", "uniform", low=-0.1, high=0.1, relative=True),
        Uncertain("a", "uniform", low=-0.1, high=0.1, relative=True))))  # a design variable: its own value
    problems = robust_fmu_problems(study, variables, "car.fmu")
    assert len(problems) == 4, problems
    assert "'z' is 'input' in car.fmu, not a parameter" in problems[0]
    assert "'g' is a constant in car.fmu" in problems[1]
    assert all("relative to a nominal of 0, so it never scatters" in p for p in problems[2:])


def test_a_killed_run_resumed_with_other_robust_settings_is_refused_naming_each_change(models, tmp_path):
    models["kill_at"] = 20
    with pytest.raises(Kill):
        optimisation.start(STUDY, tmp_path / "fake.fmu", SETTINGS, tmp_path / "run", workers=0)
    models["kill_at"] = None
    other = dataclasses.replace(STUDY, robust=dataclasses.replace(STUDY.robust, samples=16, seed=4))
    with pytest.raises(StudyError) as raised:
        optimisation.resume(tmp_path / "run", study=other, workers=0)
    assert "robust.samples: 8 in the run, 16 now; robust.seed: 3 in the run, 4 now" in str(raised.value)
    assert models["done"] == 20  # nothing simulated in the other worlds


def test_samples_csv_gives_a_load_cases_own_uncertain_parameter_and_each_cases_values(models, tmp_path):
    cases = (LoadCase("rough", None, STUDY.simulation), LoadCase("smooth", None, STUDY.simulation))
    own = Uncertain("a", "uniform", low=-0.1, high=0.1, relative=True, load_cases=("rough",))
    study = dataclasses.replace(STUDY, load_cases=cases, robust=dataclasses.replace(
        STUDY.robust, uncertain=(*STUDY.robust.uncertain, own)))
    simulation.simulate(study, str(tmp_path / "fake.fmu"), assignments={"a": 0.4}, out=tmp_path / "sim")
    with open(tmp_path / "sim" / "samples.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 8 and {"m", "u", "a (rough)", "J1 (rough)", "J1 (smooth)"} <= set(rows[0])
    a = np.array([float(r["a (rough)"]) for r in rows])
    assert np.all(np.abs(a / 0.4 - 1.0) <= 0.1) and len(set(a)) == 8  # scattered around the design's 0.4
    m, u = (np.array([float(r[k]) for r in rows]) for k in ("m", "u"))
    np.testing.assert_allclose([float(r["J1 (rough)"]) for r in rows], (a - 0.2) ** 2 + m + u)
    np.testing.assert_allclose([float(r["J1 (smooth)"]) for r in rows], (0.4 - 0.2) ** 2 + m + u)


def test_a_scatter_beyond_the_fmus_declared_range_is_refused_before_every_design_fails_on_it():
    variables = {**VARIABLES, "mass": dataclasses.replace(VARIABLES["m"], name="mass", start="580", min="0.0"),
                 "a": dataclasses.replace(VARIABLES["a"], max="1.05")}
    study = dataclasses.replace(robust_study(), robust=Robustness(32, uncertain=(
        Uncertain("mass", "uniform", low=-10.0, high=-5.0),  # absolute: every world's mass negative
        Uncertain("a", "uniform", low=-0.1, high=0.1, relative=True))))  # 1.1 at the design's high end
    problems = robust_fmu_problems(study, variables, "car.fmu")
    assert len(problems) == 2, problems
    assert "below its declared min 0.0 in car.fmu" in problems[0] and "above its declared max 1.05" in problems[1]
    within = dataclasses.replace(study, robust=Robustness(32, uncertain=(
        Uncertain("mass", "uniform", low=-0.1, high=0.1, relative=True),
        Uncertain("a", "uniform", low=-0.04, high=0.04, relative=True))))
    assert robust_fmu_problems(within, variables, "car.fmu") == []


def test_a_value_an_absolute_scatter_would_silently_replace_is_refused(models, tmp_path):
    with pytest.raises(StudyError, match="--set m: it scatters with an absolute distribution"):
        simulation.simulate(STUDY, str(tmp_path / "fake.fmu"), assignments={"m": 3.0}, out=tmp_path / "sim")
    assert models["done"] == 0
    path = study_text(tmp_path, 'statistic = "mean"')  # m ~ N(0, 1), absolute
    path.write_text(path.read_text() + "[fixed_parameters]\nm = 3.0\n")
    with pytest.raises(StudyError, match="m is a fixed parameter: an absolute distribution would replace its value"):
        load_study(path)


INPUTS = "".join(f"""[[inputs]]
input = "{name}"
signal = "iso8608"
iso_class = "C"
speed_m_s = 20.0
seed = 1
position_m = {position}
""" for name, position in (("zf", 0.0), ("zr", 2.5)))


def test_seeds_naming_one_of_the_inputs_that_share_a_realisation_is_refused(tmp_path):
    path = study_text(tmp_path, 'statistic = "mean"', 'seeds = ["zf"]')
    path.write_text(path.read_text().replace("[robust]", INPUTS + "[robust]"))
    with pytest.raises(StudyError, match="seeds names zf but not zr, which sees the same realisation"):
        load_study(path)
    path.write_text(path.read_text().replace('seeds = ["zf"]', 'seeds = ["zf", "zr"]'))
    assert load_study(path).robust.seeds == ("zf", "zr")
