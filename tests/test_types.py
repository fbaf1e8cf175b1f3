"""The package type-checks: mypy --strict over src/cosim_opt, as configured in pyproject.toml."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_mypy_finds_no_error_in_the_package():
    done = subprocess.run([sys.executable, "-m", "mypy", "--no-incremental"], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_public_api_is_importable_from_the_package():
    import cosim_opt
    for name in cosim_opt.__all__:
        assert getattr(cosim_opt, name) is not None, name
    from cosim_opt import Evaluator, load_study, start  # noqa: F401
