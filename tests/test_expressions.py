"""The expressions of derived objectives and constraints: arithmetic computed by walking a
checked tree, everything else refused with what is allowed; Python functions by name."""
from __future__ import annotations

import math
import sys

import pytest

from cosim_opt.errors import CosimOptError
from cosim_opt.problem.expressions import function_value, load_function, parse

VALUES = {"kf1": 12000.0, "kr1": 9000.0, "bf": 1500.0, "br": 800.0, "J1": 3.0, "J2": 4.0}


def test_a_cost_model_and_a_ratio_are_the_arithmetic_they_say():
    cost = parse("0.02*kf1 + 0.02*kr1 + 0.5*(bf + br)")
    assert cost.names == {"kf1", "kr1", "bf", "br"}
    assert cost.value(VALUES) == pytest.approx(0.02 * 12000 + 0.02 * 9000 + 0.5 * (1500 + 800))
    assert parse("J1 / J2").value(VALUES) == pytest.approx(0.75)


@pytest.mark.parametrize("text, expected", [
    ("-2**2", -4.0), ("2**-1", 0.5), ("2**3**2", 2.0**9), ("(1 + 2) * 3 - 4 / 8", 8.5), ("+J1 - -J2", 7.0),
    ("sqrt(J1**2 + J2**2)", 5.0), ("abs(J1 - J2)", 1.0), ("max(J1, J2, 3.5)", 4.0), ("min(J1, J2)", 3.0),
    ("exp(log(J2))", 4.0), ("log10(1000)", 3.0), ("sin(0) + cos(0)", 1.0), ("1e3 * J1", 3000.0)])
def test_operators_precedence_and_functions(text, expected):
    assert parse(text).value(VALUES) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("text, phrase", [
    ("__import__('os')", "the function '__import__' is not allowed"),
    ("__import__('os').system('true')", "system\" is not allowed in an expression: only abs"),
    ("open('x')", "the function 'open' is not allowed"),
    ("math.sqrt(J1)", "'math.sqrt' is not allowed"),
    ("J1.real", "(attribute access)"),
    ("VALUES[0]", "(indexing)"),
    ("J1 if J2 else 0", "(if/else)"),
    ("J1 < J2", "(a comparison)"),
    ("lambda: 1", "(lambda)"),
    ("'text'", "'text' is not allowed"),
    ("True", "True is not allowed"),
    ("__builtins__", "the name '__builtins__' is not allowed"),
    ("(J1 := 2)", "is not allowed in an expression"),
    ("sqrt(J1, J2)", "sqrt takes one argument"),
    ("max(J1)", "max takes two or more arguments"),
    ("max(*J1)", "max takes two or more arguments"),
    ("sqrt(x=J1)", "sqrt takes one argument"),
    ("sqr(J1)", "did you mean 'sqrt'"),
    ("0.5 * (bf + ", "is not a valid expression"),
    ("J1; J2", "is not a valid expression"),
])
def test_anything_else_is_refused_saying_what_is_allowed(text, phrase):
    with pytest.raises(ValueError) as e:
        parse(text)
    assert phrase in str(e.value)
    assert "+ - * / **" in str(e.value) or "only abs, sqrt" in str(e.value) or "takes" in str(e.value) \
        or "the name" in str(e.value)


@pytest.mark.parametrize("text, phrase", [
    ("J1 / (J2 - 4)", "division by zero"), ("sqrt(J1 - J2)", "math domain error"), ("log(J2 - 4)", "math domain"),
    ("(J1 - J2) ** 0.5", "math domain error"),  # never a complex number
    ("10 ** 400", "range"), ("exp(1000)", "range"), ("nothere + 1", "no value for nothere")])
def test_a_value_that_cannot_be_computed_is_an_error_not_a_number(text, phrase):
    with pytest.raises(CosimOptError, match=phrase):
        parse(text).value(VALUES)


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    (tmp_path / "vehicle_models.py").write_text(
        "def cost(design, metrics):\n    return 0.02 * design['kf1'] + metrics['J1']\n"
        "def broken(design, metrics):\n    return 'cheap'\n"
        "total_mass = 1200.0\n")
    (tmp_path / "raises_on_import.py").write_text("raise RuntimeError('no licence')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield
    for name in ("vehicle_models", "raises_on_import"):
        sys.modules.pop(name, None)
    load_function.cache_clear()


def test_a_function_by_name_gets_the_design_and_the_metrics(user_module):
    assert function_value("vehicle_models:cost", {"kf1": 10000.0}, {"J1": 3.0}) == pytest.approx(203.0)
    with pytest.raises(CosimOptError, match="returned 'cheap', not a number"):
        function_value("vehicle_models:broken", {}, {})


@pytest.mark.parametrize("spec, phrase", [
    ("vehicle_models.cost", "must be written 'package.module:function'"),
    ("no_such_package.models:cost", "cannot import 'no_such_package.models'"),
    ("raises_on_import:f", "importing 'raises_on_import' failed: RuntimeError: no licence"),
    ("vehicle_models:cots", "has no 'cots' (did you mean 'cost'"),
    ("vehicle_models:total_mass", "'total_mass' is a float, not a function"),
])
def test_a_function_that_cannot_be_had_says_why(user_module, spec, phrase):
    with pytest.raises(ValueError) as e:
        load_function(spec)
    assert phrase in str(e.value)


def test_the_parser_never_calls_eval(monkeypatch):
    import builtins

    def refuse(*_: object) -> None:
        raise AssertionError("eval called")

    monkeypatch.setattr(builtins, "eval", refuse)
    monkeypatch.setattr(builtins, "exec", refuse)
    parse.cache_clear()
    assert parse("sqrt(J2) * 2").value(VALUES) == pytest.approx(math.sqrt(4.0) * 2)
