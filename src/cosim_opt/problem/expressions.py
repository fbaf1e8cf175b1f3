"""Derived objectives and constraints: an arithmetic expression written in the study, or a
Python function named `package.module:function`.

An expression is parsed by Python's `ast` into a tree that may hold only numbers, names,
+ - * / **, unary minus and the functions of FUNCTIONS, and is computed by walking that tree:
no user text is ever given to `eval`, and nothing else (attributes, subscripts, other calls,
`__import__`) gets past `parse`.
"""
from __future__ import annotations

import ast
import functools
import importlib
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from cosim_opt.errors import CosimOptError
from cosim_opt.problem.names import suggest

FUNCTIONS: dict[str, Callable[..., float]] = {
    "abs": abs, "sqrt": math.sqrt, "exp": math.exp, "log": math.log, "log10": math.log10,
    "sin": math.sin, "cos": math.cos, "min": min, "max": max}
_OPERATORS: dict[type, Callable[[float, float], float]] = {
    ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b, ast.Pow: math.pow}  # math.pow: no complex result, overflow raises
ALLOWED = ("numbers, names, + - * / **, unary minus, parentheses and the functions "
           + ", ".join(FUNCTIONS))
_FUNCTION_SPEC = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*:[A-Za-z_][A-Za-z0-9_]*")

DerivedFunction = Callable[[dict[str, float], dict[str, float]], float]


@dataclass(frozen=True)
class Expression:
    """A parsed expression: its text, the names it reads, and its checked tree."""

    text: str
    names: frozenset[str]
    tree: ast.expr

    def value(self, values: Mapping[str, float]) -> float:
        """The expression at these values of its names; CosimOptError if it has none there
        (a division by zero, the log of a negative number, an overflow)."""
        missing = sorted(self.names - values.keys())
        if missing:
            raise CosimOptError(f"expression {self.text!r}: no value for {', '.join(missing)}")
        try:
            result = float(_value(self.tree, values))
        except (ArithmeticError, ValueError) as e:
            raise CosimOptError(f"expression {self.text!r} cannot be computed here: {e or type(e).__name__}"
                                ) from None
        if not math.isfinite(result):
            raise CosimOptError(f"expression {self.text!r} is {result} here")
        return result


# operations and calls nested in one another, at most: checking and computing a tree recurse
# once per level, and Python's parser itself gives up near 3,000 (a sum of n terms nests n - 1)
MAX_DEPTH = 200
_TOO_DEEP = (f"at most {MAX_DEPTH} (a sum or product of n terms nests n - 1 deep): write a longer formula as "
             "a function = 'module:function'")


@functools.lru_cache(maxsize=256)
def parse(text: str) -> Expression:
    """The expression of a text; ValueError naming what is not allowed (and what is)."""
    try:
        tree = ast.parse(text.strip(), mode="eval").body
    except SyntaxError as e:
        if "too many nested parentheses" in e.msg:
            raise ValueError("the expression nests more than 200 parentheses in one another, Python's limit: write "
                             "a longer formula as a function = 'module:function'") from None
        raise ValueError(f"{text!r} is not a valid expression ({e.msg}); it may hold {ALLOWED}") from None
    except (RecursionError, MemoryError):  # Python's parser, on thousands of nested operations
        raise ValueError(f"the expression nests too deep for Python to parse ({text[:40]!r}..., {len(text)} "
                         f"characters); {_TOO_DEEP}") from None
    except ValueError:  # a null character
        raise ValueError(f"{text!r} is not a valid expression; it may hold {ALLOWED}") from None
    depth = _depth(tree)
    if depth > MAX_DEPTH:
        raise ValueError(f"the expression nests {depth} operations deep ({text[:40]!r}...); {_TOO_DEEP}")
    names: set[str] = set()
    _check(tree, names)
    return Expression(text, frozenset(names), tree)


def _depth(tree: ast.expr) -> int:
    """How many operations and calls nest in one another (a name or number: 0), found without
    recursion: the tree may be deeper than Python's recursion limit."""
    deepest, stack = 0, [(tree, 0)]
    while stack:
        node, depth = stack.pop()
        children = [child for child in ast.iter_child_nodes(node) if isinstance(child, ast.expr)]
        if isinstance(node, ast.Call):
            children.remove(node.func)  # the function's name is no level
        if children:
            stack += [(child, depth + 1) for child in children]
        deepest = max(deepest, depth)
    return deepest


def _check(node: ast.expr, names: set[str]) -> None:
    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
            raise ValueError(f"{node.value!r} is not allowed in an expression: only numbers, and {ALLOWED}")
    elif isinstance(node, ast.Name):
        if node.id.startswith("__"):
            raise ValueError(f"the name {node.id!r} is not allowed in an expression")
        names.add(node.id)
    elif isinstance(node, ast.BinOp) and type(node.op) in _OPERATORS:
        _check(node.left, names)
        _check(node.right, names)
    elif isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        _check(node.operand, names)
    elif isinstance(node, ast.Call):
        called = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
        if called not in FUNCTIONS:
            raise ValueError(f"the function {called!r} is not allowed in an expression: only "
                             f"{', '.join(FUNCTIONS)}{suggest(called, FUNCTIONS)}")
        two_or_more = called in ("min", "max")
        if node.keywords or any(isinstance(a, ast.Starred) for a in node.args) \
                or (len(node.args) < 2 if two_or_more else len(node.args) != 1):
            example = f"{called}(a, b)" if two_or_more else f"{called}(x)"
            raise ValueError(f"{ast.unparse(node)!r}: {called} takes "
                             f"{'two or more arguments' if two_or_more else 'one argument'}, e.g. {example}")
        for argument in node.args:
            _check(argument, names)
    else:
        what = {ast.Attribute: "attribute access", ast.Subscript: "indexing", ast.Compare: "a comparison",
                ast.BoolOp: "and/or", ast.IfExp: "if/else", ast.Lambda: "lambda"}.get(type(node))
        shown = ast.unparse(node)
        raise ValueError(f"{shown!r} is not allowed in an expression{f' ({what})' if what else ''}: "
                         f"it may hold {ALLOWED}")


def _value(node: ast.expr, values: Mapping[str, float]) -> float:
    """The value of a tree that _check passed."""
    if isinstance(node, ast.Constant):
        assert isinstance(node.value, (int, float))  # _check
        return float(node.value)
    if isinstance(node, ast.Name):
        return values[node.id]
    if isinstance(node, ast.BinOp):
        return _OPERATORS[type(node.op)](_value(node.left, values), _value(node.right, values))
    if isinstance(node, ast.UnaryOp):
        operand = _value(node.operand, values)
        return -operand if isinstance(node.op, ast.USub) else operand
    assert isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
    return float(FUNCTIONS[node.func.id](*(_value(a, values) for a in node.args)))


@functools.lru_cache(maxsize=64)
def load_function(spec: str) -> DerivedFunction:
    """The function named 'package.module:function' (importable from sys.path, e.g. PYTHONPATH);
    ValueError saying why it cannot be had."""
    if not _FUNCTION_SPEC.fullmatch(spec):
        raise ValueError(f"function = {spec!r} must be written 'package.module:function'")
    module_name, name = spec.split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as e:
        raise ValueError(f"function = {spec!r}: cannot import {module_name!r} ({e}); is it on PYTHONPATH?"
                         ) from None
    except Exception as e:  # the user's module failing as it is imported
        raise ValueError(f"function = {spec!r}: importing {module_name!r} failed: {type(e).__name__}: {e}"
                         ) from None
    function = getattr(module, name, None)
    if function is None:
        public = [n for n in vars(module) if not n.startswith("_")]
        raise ValueError(f"function = {spec!r}: module {module_name!r} has no {name!r}{suggest(name, public)}")
    if not callable(function):
        raise ValueError(f"function = {spec!r}: {name!r} is a {type(function).__name__}, not a function")
    user_function: Callable[[dict[str, float], dict[str, float]], float] = function  # what it returns: function_value's
    return user_function


def function_value(spec: str, design: dict[str, float], metrics: dict[str, float]) -> float:
    """What the function returns for this design and these metrics, as a finite float;
    CosimOptError otherwise (the design fails, with this reason)."""
    function = load_function(spec)
    try:
        result = function(dict(design), dict(metrics))
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM while it ran: the run's, not the design's
        raise
    except SystemExit as e:  # sys.exit() in the user's code ends their function, not the run
        raise CosimOptError(f"function {spec} exited (SystemExit: {e.code}) instead of returning a number"
                            ) from None
    except BaseException as e:  # anything else it raises (GeneratorExit, RecursionError, ...) fails the design
        raise CosimOptError(f"function {spec} raised {type(e).__name__}: {e}" if str(e) else
                            f"function {spec} raised {type(e).__name__}") from None
    # a number only: float("12.5") and float(True) would take a string or a boolean for one
    if isinstance(result, (bool, np.bool_)) or not isinstance(result, (int, float, np.integer, np.floating)):
        raise CosimOptError(f"function {spec} returned {result!r}, not a number")
    try:
        value = float(result)
    except OverflowError:  # an int beyond float64 (10**400)
        raise CosimOptError(f"function {spec} returned an integer of {len(str(abs(result)))} digits, beyond "
                            "the largest float (about 1.8e308)") from None
    if not math.isfinite(value):
        raise CosimOptError(f"function {spec} returned {value}")
    return value
