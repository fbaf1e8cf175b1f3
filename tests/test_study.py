"""Study files: the schema, and every problem reported at once before anything runs."""
from __future__ import annotations

import dataclasses
import shutil
import zipfile
from pathlib import Path

import pytest

from cosim_opt.errors import FmuError, StudyError
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.checks import consistency_problems
from cosim_opt.problem.names import as_file_name
from cosim_opt.problem.study import paper_study
from cosim_opt.problem.study_file import load_study, study_from_dict, write_study

ROOT = Path(__file__).resolve().parents[1]


def test_the_shipped_example_is_the_builtin_paper_study():
    assert load_study(ROOT / "examples" / "paper.toml") == paper_study()


def test_a_written_study_reads_back_equal(tmp_path):
    write_study(paper_study(), tmp_path / "s.toml")
    assert load_study(tmp_path / "s.toml") == paper_study()


BROKEN = """
name = "broken"
optimizer = "nsga2"

[simulation]
stop_time_s = 4.5
step_s = 0.01
output_interval_s = 0.015

[road]
kind = "double_bump"
amplitude_m = 0.08
front_input = "zz01"
rear_input = "acc_rear"
front_rate_input = "dz01"
wheelbase_parameters = ["a", "bb"]

[[design_variables]]
parameter = "kf"
low = 5000.0
high = 15000.0

[[design_variables]]
parameter = "acc_front"
low = 0.0
high = 1.0

[[design_variables]]
parameter = "bf"
low = 2000.0
high = 500.0

[[objectives]]
name = "J1"
output = "acc_frnt"

[[objectives]]
name = "J2"
output = "z01"
metric = "largest"
"""


def test_every_problem_is_reported_at_once(halfcar_fmu, tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text(BROKEN)
    with pytest.raises(StudyError) as structural:
        load_study(path)
    assert len(structural.value.problems) == 1
    assert "unknown key 'optimizer' (did you mean 'optimiser'?)" in structural.value.problems[0]

    path.write_text(BROKEN.replace('optimizer = "nsga2"', ""))
    study = load_study(path)
    with pytest.raises(StudyError) as e:
        Evaluator.open(study, halfcar_fmu)
    text = "\n".join(e.value.problems)
    expected = [
        "output_interval_s = 0.015 must be a whole multiple of simulation.step_s",
        "low = 2000.0 must be below high = 500.0",
        "metric 'largest' is not one of two_norm, rms, peak, max, min, mean, final, peak_to_peak, "
        "integral_abs, integral_square, iso2631_wk_rms, iso2631_vdv",
        "design variable kf: halfcar.fmu has no variable 'kf' (did you mean",
        "design variable acc_front: 'acc_front' is 'output' in halfcar.fmu, not a parameter",
        "has no variable 'bb' (did you mean 'b'",
        "road.front_input: halfcar.fmu has no variable 'zz01' (did you mean 'z01'",
        "road.rear_input: 'acc_rear' is 'output' in halfcar.fmu, not an input",
        "objective J1: halfcar.fmu has no variable 'acc_frnt' (did you mean 'acc_front'",
        "objective J2: 'z01' is 'input' in halfcar.fmu, not an output or a local variable",
    ]
    for phrase in expected:
        assert phrase in text, f"missing: {phrase}\n--- got:\n{text}"
    assert len(e.value.problems) == len(expected)


def test_bounds_outside_the_declared_min_max_are_refused(quartercar_fmu, tmp_path):
    text = (ROOT / "tests" / "fmus" / "quartercar.toml").read_text()
    path = tmp_path / "q.toml"
    path.write_text(text.replace("high = 40000.0", "high = 400000.0"))
    with pytest.raises(StudyError, match=r"high = 400000.0 is above its declared max 100000"):
        Evaluator.open(load_study(path), quartercar_fmu)


def test_unreadable_and_invalid_files(tmp_path):
    with pytest.raises(StudyError, match="study file not found"):
        load_study(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [unclosed")
    with pytest.raises(StudyError, match="not valid TOML"):
        load_study(bad)
    bad.write_text('name = "x"\n[simulation]\nstep_s = "fast"\n')
    with pytest.raises(StudyError) as e:
        load_study(bad)
    assert any("step_s: expected a number" in p for p in e.value.problems)
    assert not any("[road]" in p for p in e.value.problems)  # an FMU without inputs needs none


def _rewrite_zip(src: Path, dest: Path, skip=lambda name: False, replace=None) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        for item in zin.infolist():
            if skip(item.filename):
                continue
            data = zin.read(item.filename)
            if replace and item.filename == "modelDescription.xml":
                data = replace(data)
            zout.writestr(item, data)


def test_an_fmu_without_a_binary_for_this_platform_is_refused(halfcar_fmu, tmp_path):
    windows_only = tmp_path / "windows_only.fmu"
    _rewrite_zip(halfcar_fmu, windows_only, skip=lambda n: n.startswith("binaries/linux64"))
    with pytest.raises(FmuError, match="no binary for this platform"):
        Evaluator.open(paper_study(), windows_only)


def test_a_model_exchange_only_fmu_without_its_functions_is_refused(halfcar_fmu, tmp_path):
    """Model exchange runs (tests/test_fmi_kinds.py), but a binary without its functions is refused
    before anything runs."""
    me_only = tmp_path / "me_only.fmu"

    def as_model_exchange(xml: bytes) -> bytes:
        return xml.replace(b"<CoSimulation ", b"<ModelExchange ").replace(
            b' canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false"', b"")

    _rewrite_zip(halfcar_fmu, me_only, replace=as_model_exchange)
    with pytest.raises(FmuError, match="cannot instantiate"):
        Evaluator.open(paper_study(), me_only)


def test_a_study_may_name_its_fmu_relative_to_itself(halfcar_fmu, tmp_path):
    shutil.copy(halfcar_fmu, tmp_path / "car.fmu")
    text = (ROOT / "examples" / "paper.toml").read_text().replace('# fmu = "../halfcar.fmu"', 'fmu = "car.fmu"')
    (tmp_path / "study.toml").write_text(text)
    study = load_study(tmp_path / "study.toml")
    assert Path(study.fmu) == tmp_path / "car.fmu"
    with Evaluator.open(study) as evaluator:
        assert evaluator.objectives(None)[0] == pytest.approx(26.249, rel=1e-3)


def _paper_with(**changes) -> dict:
    return {**paper_study().to_dict(), **changes}


@pytest.mark.parametrize("bad", ["a/b", "../x", ".hidden", "with space", "", "a\\b", "x" * 101])
def test_a_load_case_name_that_cannot_be_a_file_name_is_refused_when_read(bad):
    data = _paper_with(load_cases=[{"name": "bump"}, {"name": bad}])
    with pytest.raises(StudyError) as e:
        study_from_dict(data, source="s.toml")
    (problem,) = e.value.problems
    assert problem.startswith("s.toml: [[load_cases]] #2: ")
    if bad:
        assert f"name = {bad!r}" in problem and "letters, digits, '.', '_' and '-', not starting with a dot" in problem


def test_a_bad_load_case_name_in_a_file_is_refused_naming_its_line(tmp_path):
    path = tmp_path / "s.toml"
    text = (ROOT / "examples" / "paper.toml").read_text() + '\n[[load_cases]]\nname = "bump"\n\n[[load_cases]]\nname = "../x"  # up\n'
    path.write_text(text)
    line = text.splitlines().index('name = "../x"  # up') + 1
    with pytest.raises(StudyError) as e:
        load_study(path)
    assert e.value.problems == [f"{path}: [[load_cases]] #2 (line {line}): name = '../x': a load case's name names "
                                "its figures and time-series files, so it must be a plain file name (letters, "
                                "digits, '.', '_' and '-', not starting with a dot, at most 100 characters), "
                                "e.g. '_x'"]


@pytest.mark.parametrize("good", ["bump", "rough-B.2", "case_1", "a..b"])
def test_plain_load_case_names_are_accepted(good):
    assert study_from_dict(_paper_with(load_cases=[{"name": good}])).load_cases[0].name == good


def test_a_study_name_that_cannot_be_a_directory_name_is_refused_when_read(tmp_path):
    with pytest.raises(StudyError, match=r"s.toml: name = '\.\./up': a study's name names its run directory, so it "
                                         r"must be a plain file name .* e.g. '_up'"):
        study_from_dict(_paper_with(name="../up"), source="s.toml")
    unnamed = tmp_path / "my study.toml"
    write_study(paper_study(), unnamed)
    unnamed.write_text(unnamed.read_text().replace('name = "paper"\n', ""))
    with pytest.raises(StudyError, match=r"name \(the file's, none is given\) = 'my study'.*e.g. 'my_study'"):
        load_study(unnamed)
    programmatic = dataclasses.replace(paper_study(), name="a/b")  # not read from a file: the checks see it
    assert any("name = 'a/b'" in p for p in consistency_problems(programmatic))


def test_a_fixed_parameter_that_is_no_number_is_refused_by_name():
    with pytest.raises(StudyError) as e:
        study_from_dict(_paper_with(fixed_parameters={"zc_0": 0.0, "M": "600", "on": True}), source="s.toml")
    assert e.value.problems == [
        "s.toml: [fixed_parameters] M = '600' must be a number, written without quotes: M = 600",
        "s.toml: [fixed_parameters] on = True must be a number"]


def test_the_skeletons_study_name_of_a_model_name_with_spaces_is_a_file_name():
    assert as_file_name("Half car (v2)") == "Half_car__v2_" and as_file_name("...") == "study"
    assert study_from_dict(_paper_with(name=as_file_name(".my model/2"))).name == "my_model_2"
