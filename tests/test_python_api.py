"""The Python API as docs/python-api.md shows it: the page's examples run, in order, on the
half car; the façade's names build a study without reaching into the sub-packages; a run's
front comes back as rows; a study built with lists resumes its run; a script without
`if __name__ == "__main__":` runs once, not once more in every figure-drawing process."""
from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import cosim_opt
from cosim_opt import CosimOptError, front_rows, load_study, resume, Settings, start

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "python-api.md"


def python_blocks(page: Path) -> list[str]:
    return re.findall(r"(?ms)^```python\n(.*?)^```", page.read_text(encoding="utf-8"))


@pytest.mark.slow  # it builds the half car (as its fixture makes every test that uses it)
def test_the_pages_examples_run_in_order_on_the_half_car(halfcar_fmu, tmp_path, monkeypatch):
    blocks = python_blocks(PAGE)
    assert len(blocks) >= 8  # a study, a file, its errors, one design, a run, a resume, the rows, the store ...
    (tmp_path / "halfcar.fmu").symlink_to(halfcar_fmu)
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {"__name__": "python_api_page"}
    for number, block in enumerate(blocks, start=1):
        try:
            exec(compile(block, f"{PAGE.name}, python block {number}", "exec"), namespace)
        except Exception as error:  # which block, not only which line of the exec
            raise AssertionError(f"python block {number} of {PAGE} fails: {error!r}\n{block}") from error
    # what the page's cells leave behind is what it says they do
    assert (tmp_path / "runs" / "front_axle" / "pareto.csv").is_file()
    assert (tmp_path / "report_copy" / "report.html").is_file()


def test_every_name_the_page_imports_is_the_packages_own():
    imported = {name.strip() for block in python_blocks(PAGE)
                for names in re.findall(r"^from cosim_opt import (.+)$", block, re.M)
                for name in names.split(",")}
    assert imported and imported <= set(cosim_opt.__all__)
    # and the page names every name of the façade, so that none goes undocumented
    text = PAGE.read_text(encoding="utf-8")
    undocumented = [name for name in cosim_opt.__all__ if name != "__version__" and f"`{name}" not in text]
    assert undocumented == []


def test_a_study_of_the_facades_dataclasses_alone_is_one_a_file_writes(tmp_path):
    from cosim_opt import DesignVariable, Execution, Input, Objective, Simulation, Study, write_study
    study = Study(name="oscillator", simulation=Simulation(stop_time_s=2.0, step_s=0.01, output_interval_s=0.01),
                  inputs=(Input("u", "sine", amplitude=1.0, frequency_hz=2.0),),
                  design_variables=(DesignVariable("c", 1.0, 30.0),), objectives=(Objective("settling", "x"),),
                  execution=Execution(workers=0))
    write_study(study, tmp_path / "oscillator.toml")
    assert load_study(tmp_path / "oscillator.toml") == study


def test_front_rows_are_pareto_csvs_rows_as_numbers(halfcar_fmu, tmp_path):
    study = load_study(ROOT / "examples" / "paper.toml")
    outcome = start(study, halfcar_fmu, Settings(pop_size=6, generations=2), tmp_path / "run", workers=0)
    rows = front_rows(outcome.run_dir)
    assert len(rows) == len(outcome.result.front)
    assert sorted(tuple(row[d.parameter] for d in study.design_variables) for row in rows) == \
        sorted(tuple(e.x) for e in outcome.result.front)
    assert {"A", "B", "C", "D", "E"} <= {pick for row in rows for pick in str(row["label"]).split(";")}
    assert all(isinstance(value, float) for row in rows for key, value in row.items() if key != "label")
    (outcome.run_dir / "pareto.csv").unlink()
    with pytest.raises(CosimOptError, match=r"pareto\.csv.*rebuild\("):
        front_rows(outcome.run_dir)
    with pytest.raises(CosimOptError, match="not a cosim-opt run directory"):
        front_rows(tmp_path)


def test_a_study_built_with_lists_resumes_the_run_it_started(halfcar_fmu, tmp_path):
    tupled = load_study(ROOT / "examples" / "paper.toml")
    listed = dataclasses.replace(tupled, design_variables=list(tupled.design_variables),
                                 objectives=list(tupled.objectives))
    start(listed, halfcar_fmu, Settings(pop_size=4, generations=1), tmp_path / "run", workers=0)
    resumed = resume(tmp_path / "run", study=listed, workers=0)  # the same study, not "another"
    assert len(resumed.result.history) == 1
    other = dataclasses.replace(tupled, design_variables=tupled.design_variables[:-1])
    with pytest.raises(cosim_opt.StudyError, match="differs"):
        resume(tmp_path / "run", study=other, workers=0)


def test_a_script_without_a_main_guard_runs_once_with_workers_0(halfcar_fmu, tmp_path):
    script = tmp_path / "optimise.py"
    script.write_text(
        "import os\n"
        "from cosim_opt import Settings, paper_study, start\n"
        "print('the script runs', flush=True)\n"
        f"start(paper_study(), {str(halfcar_fmu)!r}, Settings(pop_size=4, generations=1), workers=0)\n",
        encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("the script runs") == 1, done.stdout + done.stderr
    assert "Traceback" not in done.stderr
    runs = list((tmp_path / "runs").iterdir())
    assert len(runs) == 1  # no other run started by a drawing process
    assert (runs[0] / "level_diagrams_objectives.png").is_file()  # its figures drawn all the same
