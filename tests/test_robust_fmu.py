"""Robust design through the real stack, on the native C test FMU (tests/fmus/native_fmi2.c):
for p >= 0.8 its output y is p q t, so at t = 1 s an analytic function of its parameters. With q
normal and p uniform around the design's value, `cosim-opt simulate` meets the known mean,
standard deviation and 90 % quantile within three standard errors at N = 64, for every
sampling method; and `cosim-opt run` on two worker processes stores every sample of every design."""
from __future__ import annotations

import json
import sqlite3

import numpy as np
import pytest
from scipy import integrate, optimize, stats

from cosim_opt.cli import main

P, TOLERANCE, Q_STD = 0.95, 0.05, 0.2  # p uniform in P (1 +- TOLERANCE), q ~ N(1, Q_STD)

STUDY = """name = "robust_native"
[simulation]
stop_time_s = 1.0
step_s = 0.01
output_interval_s = 0.01
[[inputs]]
input = "u"
signal = "constant"
value = 0.0
[[design_variables]]
parameter = "p"
low = 0.9
high = 1.0
[[objectives]]
name = "mean"
output = "y"
metric = "final"
[[objectives]]
name = "std"
output = "y"
metric = "final"
statistic = "std"
[[objectives]]
name = "q90"
output = "y"
metric = "final"
statistic = "quantile"
q = 0.9
[robust]
samples = {samples}
method = "{method}"
[[robust.uncertain]]
parameter = "q"
distribution = "normal"
mean = 1.0
std = {q_std}
[[robust.uncertain]]
parameter = "p"
distribution = "uniform"
low = -{tolerance}
high = {tolerance}
relative = true
"""


def known_answers() -> list[float]:
    """Mean, standard deviation and 90 % quantile of y = p q."""
    low, high = P * (1 - TOLERANCE), P * (1 + TOLERANCE)
    p_mean, p_square = (low + high) / 2, (low * low + low * high + high * high) / 3
    mean = p_mean * 1.0
    std = np.sqrt(p_square * (1.0 + Q_STD ** 2) - mean ** 2)

    def cdf(t: float) -> float:  # P(p q <= t), p > 0
        return integrate.quad(lambda p: stats.norm.cdf((t / p - 1.0) / Q_STD), low, high)[0] / (high - low)
    return [mean, float(std), optimize.brentq(lambda t: cdf(t) - 0.9, 0.0, 5.0)]


def study_file(tmp_path, method: str, samples: int = 64):
    path = tmp_path / f"{method}.toml"
    path.write_text(STUDY.format(samples=samples, method=method, q_std=Q_STD, tolerance=TOLERANCE))
    return path


@pytest.mark.parametrize("method", ["sobol", "lhs", "random"])
def test_simulate_meets_the_known_statistics_of_an_analytic_fmu_within_three_standard_errors(
        native_fmu, tmp_path, capsys, method):
    assert main(["simulate", "--fmu", str(native_fmu), "--study", str(study_file(tmp_path, method)),
                 "--set", f"p={P}", "--out", str(tmp_path / "sim"), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["samples"] == 64
    values = [result[name] for name in ("mean", "std", "q90")]
    errors = [result["standard_errors"][name] for name in ("mean", "std", "q90")]
    truth = known_answers()
    assert all(abs(v - t) <= 3 * e for v, t, e in zip(values, truth, errors)), (values, truth, errors)
    rows = np.loadtxt(tmp_path / "sim" / "samples.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(rows[:, 3], rows[:, 1] * rows[:, 2], rtol=1e-9)  # mean column: y = q p per sample


def test_a_robust_run_on_worker_processes_stores_every_sample_of_every_design(native_fmu, tmp_path):
    out = tmp_path / "run"
    assert main(["run", "--fmu", str(native_fmu), "--study", str(study_file(tmp_path, "sobol", 8)),
                 "--out", str(out), "--pop-size", "4", "--generations", "2", "--workers", "2"]) == 0
    with sqlite3.connect(out / "run.sqlite") as db:
        (designs,), = db.execute("SELECT COUNT(*) FROM evaluations WHERE status = 'ok'").fetchall()
        (samples,), = db.execute("SELECT COUNT(*) FROM samples WHERE status = 'ok'").fetchall()
        (errors,), = db.execute("SELECT f_se FROM evaluations LIMIT 1").fetchall()
    # each design's 8 samples, the reference design's too (the report's Table 2)
    assert designs >= 4 and samples == 8 * (designs + 1) and len(json.loads(errors)) == 3
    header = (out / "pareto.csv").read_text().splitlines()[0].split(",")
    assert header[-3:] == ["mean_se", "std_se", "q90_se"]
