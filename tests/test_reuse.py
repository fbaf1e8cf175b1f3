"""halfcar.fmu outside cosim-opt: other checkers, another co-simulation engine, a native host,
and the run's report in a real browser."""
from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

from conftest import PlainFmpyDriver

ROAD_INPUTS = ("z01", "z02", "dz01", "dz02")
OUTPUTS = ("acc_front", "acc_rear", "defl_front", "defl_rear", "theta", "z1")


def paper_road():
    from cosim_opt.problem.roads import double_bump, secant_rates
    t = np.arange(451) * 0.01
    front, rear = double_bump(t, 0.08), double_bump(t - 0.09, 0.08)
    return {"z01": front, "z02": rear, "dz01": secant_rates(front, 0.01), "dz02": secant_rates(rear, 0.01)}


def test_fmutool_finds_no_problem(halfcar_fmu):
    exe = shutil.which("fmutool", path=str(Path(sys.executable).parent))
    assert exe, "fmutool (fmu-manipulation-toolbox) is a test dependency"
    done = subprocess.run([exe, "-input", str(halfcar_fmu), "-check"], capture_output=True, text=True, timeout=120)
    text = done.stdout + done.stderr
    assert done.returncode == 0, text
    assert "compliant with FMI-2.0" in text and "No semantic error" in text
    assert not [line for line in text.splitlines() if "ERROR" in line or "WARNING" in line], text


def test_libcosim_runs_the_paper_scenario_like_fmpy(halfcar_fmu):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    road = paper_road()
    execution = CosimExecution.from_step_size(step_size=10_000_000)  # 0.01 s in ns
    index = execution.add_local_slave(local_slave=CosimLocalSlave(fmu_path=str(halfcar_fmu), instance_name="car"))
    refs = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
    manipulator = CosimManipulator.create_override()
    execution.add_manipulator(manipulator=manipulator)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer=observer)
    in_refs, out_refs = [refs[n] for n in ROAD_INPUTS], [refs[n] for n in OUTPUTS]
    samples = []
    for k in range(450):
        manipulator.slave_real_values(index, in_refs, [float(road[n][k]) for n in ROAD_INPUTS])
        execution.step()
        samples.append(observer.last_real_values(index, out_refs))
    libcosim = np.array(samples)

    driver = PlainFmpyDriver(halfcar_fmu)
    try:
        fmpy = driver.run(0.01, 4.5, {}, road, OUTPUTS)[1:]
    finally:
        driver.close()
    assert np.abs(fmpy).max() > 0
    scale = np.abs(fmpy).max(axis=0)  # relative to each output's own size
    assert np.max(np.abs(libcosim - fmpy) / scale) < 1e-9


def libpython() -> Path:
    return Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("LDLIBRARY")


def readme_block(marker: str) -> str:
    """The shell block that follows `<!-- marker -->` in the README."""
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    after = text[text.index(f"<!-- {marker} -->"):]
    return after.split("```sh\n", 1)[1].split("```", 1)[0]


def test_the_readmes_native_host_recipe_runs_the_fmu_and_needs_the_preload(halfcar_fmu, tmp_path):
    shutil.copy(halfcar_fmu, tmp_path / "halfcar.fmu")
    recipe = readme_block("ecos-recipe")
    # as the README says: this environment's python3 first on PATH, nothing else set up
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    env.pop("LD_LIBRARY_PATH", None)
    env.pop("LD_PRELOAD", None)
    done = subprocess.run(["bash", "-euo", "pipefail", "-c", recipe], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stdout + done.stderr
    with open(tmp_path / "halfcar.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    time_column = next(k for k in rows[0] if "time" in k.lower())
    assert len(rows) >= 451 and float(rows[-1][time_column]) == pytest.approx(4.5)
    acc = next(k for k in rows[0] if "acc_front" in k)
    assert max(abs(float(r[acc])) for r in rows) == 0.0  # no road input: the car stays at rest
    # the same command without the preload: the FMU's library cannot resolve libpython
    without = subprocess.run(["bash", "-euo", "pipefail", "-c", recipe.replace("LD_PRELOAD=", "UNUSED_PRELOAD=")],
                             cwd=tmp_path, env=env, capture_output=True, timeout=180)
    assert without.returncode != 0
    assert libpython().is_file()


def test_the_fmu_carries_its_python_requirements(halfcar_fmu):
    import zipfile
    with zipfile.ZipFile(halfcar_fmu) as z:
        requirements = z.read("resources/requirements.txt").decode()
    assert requirements.split() == ["numpy>=1.24"]
    done = subprocess.run([sys.executable, "-m", "pythonfmu", "deploy", "-f", str(halfcar_fmu)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr


CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def report_run(halfcar_fmu, tmp_path_factory):
    from cosim_opt.cli import main
    out = tmp_path_factory.mktemp("report") / "run"
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(out), "--pop-size", "16",
                 "--generations", "3", "--workers", "0"]) == 0
    return out


def test_the_report_is_one_self_contained_file(report_run):
    page = (report_run / "report.html").read_text()
    # nothing to fetch: no external src, href, stylesheet or script (XML namespace names are no fetch)
    import re
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//)|url\(\s*["']?https?:|<link|<script\s+src""", page)
    assert set(re.findall(r"https?://[^\s\"'<>]+", page)) <= {
        "http://www.w3.org/2000/svg", "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
    assert page.count("data:image/png;base64,") == 6
    for phrase in ("paper J1", "E (trade-off)", "FMU sha256", "Failed designs", "Convergence", "[simulation]"):
        assert phrase in page


def test_the_report_renders_in_headless_chromium(report_run, tmp_path):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("no chromium on this machine (.ci/run installs Debian's chromium)")
    url = (report_run / "report.html").as_uri()
    dom = subprocess.run([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'a'}",
                          "--virtual-time-budget=5000", "--enable-logging=stderr", "--v=0", "--dump-dom", url],
                         capture_output=True, text=True, timeout=120)
    assert dom.returncode == 0, dom.stderr
    body = next(line for line in dom.stdout.splitlines() if "<body" in line)
    assert 'data-images-loaded="6"' in body and 'data-images="6"' in body  # every figure decoded
    assert "data-script-errors" not in body
    assert "<table>" in dom.stdout and "E (trade-off)" in dom.stdout
    console = [line for line in dom.stderr.splitlines() if ":CONSOLE" in line]
    assert console == [], console
    shot = tmp_path / "shot.png"
    done = subprocess.run([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'b'}",
                           "--window-size=1300,3000", f"--screenshot={shot}", url],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and shot.is_file(), done.stderr
    import matplotlib.image
    pixels = matplotlib.image.imread(shot)
    assert pixels.shape[0] >= 3000 and pixels[..., :3].std() > 0.05  # a page, not a blank
