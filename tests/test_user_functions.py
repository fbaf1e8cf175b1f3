"""A user's `function =` objective: whatever it raises fails its design with a reason that
names the function; only Ctrl-C and SIGTERM (KeyboardInterrupt) end the run."""
from __future__ import annotations

import sys

import pytest

from cosim_opt.errors import CosimOptError
from cosim_opt.problem.expressions import function_value, load_function


@pytest.fixture
def functions(tmp_path, monkeypatch):
    (tmp_path / "raising_functions.py").write_text("""
def bad(design, metrics):
    raise ValueError("bad thing")

def generator_exit(design, metrics):
    raise GeneratorExit

def deep(design, metrics):
    return deep(design, metrics)

def huge(design, metrics):
    return 10 ** 400
""")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield
    sys.modules.pop("raising_functions", None)
    load_function.cache_clear()


@pytest.mark.parametrize("name, says", [
    ("bad", "raised ValueError: bad thing"),
    ("generator_exit", "raised GeneratorExit"),
    ("deep", "raised RecursionError: maximum recursion depth exceeded"),
    ("huge", "returned an integer of 401 digits, beyond the largest float"),
])
def test_what_a_function_raises_fails_its_design_naming_the_function(functions, name, says):
    with pytest.raises(CosimOptError, match=f"^function raising_functions:{name} {says}"):
        function_value(f"raising_functions:{name}", {}, {})
