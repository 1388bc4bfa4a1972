"""The rules file of the fuzzy gains: its syntax, parsed into variables, terms and rules.

A rules file (``docs/fuzzy-rules.md``) declares the input and output variables of the two
Mamdani stages (:data:`STAGE1_INPUTS` -> ``k_cred``, :data:`STAGE2_INPUTS` -> ``k_in``), their
universes and membership functions, and the rules ``IF cond THEN output IS term [WEIGHT w]``.
:func:`parse_rules` turns its text into a :class:`RuleSet`; the membership functions are sampled
on the universes exactly as scikit-fuzzy samples them (:func:`membership`), without importing
it. No file I/O: :mod:`aigtool.rules` reads the files.
"""

from __future__ import annotations

import hashlib
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool.errors import ConfigError
from aigtool.grid.cells import N_SENSOR_KINDS

__all__ = ["INPUTS", "MAX_COUNT_ROWS", "MF_PARAMS", "OUTPUTS", "SENSOR_ROWS", "STAGE1_INPUTS",
           "STAGE2_INPUTS", "Cond", "Rule", "RuleSet", "Term", "Variable", "cond_vars",
           "membership", "parse_rules", "rule_error"]

#: Names of the variables the two stages read and write, in the order the rules file docs list.
STAGE1_INPUTS: tuple[str, ...] = ("quality", "motion", "neighbourhood", "count")
STAGE2_INPUTS: tuple[str, ...] = ("k_cred", "quality", "count", "age", "sensors")
OUTPUTS: tuple[str, ...] = ("k_cred", "k_in")
INPUTS: tuple[str, ...] = ("quality", "motion", "neighbourhood", "count", "age", "sensors")

#: Membership function name -> number of parameters (skfuzzy.membership argument order).
MF_PARAMS: dict[str, int] = {"trimf": 3, "trapmf": 4, "gaussmf": 2, "sigmf": 2, "smf": 2,
                             "zmf": 2}

_KEYWORDS = {"input", "output", "term", "range", "step", "if", "then", "is", "and", "or", "not",
             "weight"}
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_TOKEN = re.compile(r"\s*(\(|\)|[^\s()]+)")
_MAX_UNIVERSE = 100_001
MAX_COUNT_ROWS = 1000
"""Largest number of count rows (``ceil(count RANGE hi) + 1``) a rules file may ask for."""
SENSOR_ROWS = N_SENSOR_KINDS + 1
"""Rows of the ``sensors`` input: the number of distinct sensor kinds seen, 0..N_SENSOR_KINDS."""



@dataclass(frozen=True)
class Term:
    """A linguistic term: a membership function sampled on its variable's universe."""

    name: str
    mf: str
    params: tuple[float, ...]
    values: npt.NDArray[np.float64] = field(repr=False, compare=False)
    line: int = 0


@dataclass(frozen=True)
class Variable:
    """A fuzzy variable: a universe (float64, shape (n,)) and its terms, in file order."""

    name: str
    is_output: bool
    lo: float
    hi: float
    step: float
    universe: npt.NDArray[np.float64] = field(repr=False, compare=False)
    terms: dict[str, Term] = field(compare=False)
    line: int = 0


# A condition node: ("is", var, term) | ("not", node) | ("and", a, b) | ("or", a, b)
Cond = tuple[Any, ...]


@dataclass(frozen=True)
class Rule:
    """``IF cond THEN output IS term [WEIGHT w]`` of one stage."""

    cond: Cond
    output: str
    term: str
    weight: float
    line: int
    text: str


@dataclass(frozen=True, eq=False)
class RuleSet:
    """A parsed rules file: variables by name, rules in file order, and the text's SHA-256."""

    source: str
    sha256: str
    variables: dict[str, Variable]
    rules: tuple[Rule, ...]
    n_lines: int
    # per rule set caches of the evaluators (skfuzzy systems, defuzzifiers)
    evaluators: dict[Any, Any] = field(default_factory=dict, repr=False)

    def stage_rules(self, output: str) -> tuple[Rule, ...]:
        """Return the rules whose consequent is `output` ('k_cred' or 'k_in'), in file order."""
        return tuple(r for r in self.rules if r.output == output)


def rule_error(source: str, line: int, what: str) -> ConfigError:
    """Return the ConfigError ``"<source>:<line>: <what>"`` of a rules file."""
    return ConfigError(f"{source}:{line}: {what}")


def _number(tok: str, source: str, line: int, what: str) -> float:
    try:
        value = float(tok)
    except ValueError:
        raise rule_error(source, line, f"{what}: expected a number, got '{tok}'") from None
    if not math.isfinite(value):
        raise rule_error(source, line, f"{what}: expected a finite number, got '{tok}'")
    return value


# The membership functions of skfuzzy.membership (scikit-fuzzy 0.5, BSD licence), operation
# for operation, so that the sampled terms are skfuzzy's bit for bit (tested) without importing
# skfuzzy (and scipy) to parse a rules file.

def _trimf(x: npt.NDArray[np.float64], abc: npt.ArrayLike) -> npt.NDArray[np.float64]:
    a, b, c = np.r_[abc]
    y = np.zeros(len(x))
    if a != b:
        idx = np.nonzero(np.logical_and(a < x, x < b))[0]
        y[idx] = (x[idx] - a) / float(b - a)
    if b != c:
        idx = np.nonzero(np.logical_and(b < x, x < c))[0]
        y[idx] = (c - x[idx]) / float(c - b)
    at_b = np.nonzero(x == b)
    y[at_b] = 1
    return y


def _trapmf(x: npt.NDArray[np.float64], abcd: npt.ArrayLike) -> npt.NDArray[np.float64]:
    a, b, c, d = np.r_[abcd]
    y = np.ones(len(x))
    idx = np.nonzero(x <= b)[0]
    y[idx] = _trimf(x[idx], np.r_[a, b, b])
    idx = np.nonzero(x >= c)[0]
    y[idx] = _trimf(x[idx], np.r_[c, c, d])
    idx = np.nonzero(x < a)[0]
    y[idx] = np.zeros(len(idx))
    idx = np.nonzero(x > d)[0]
    y[idx] = np.zeros(len(idx))
    return y


def _smf(x: npt.NDArray[np.float64], a: float, b: float) -> npt.NDArray[np.float64]:
    y = np.ones(len(x))
    y[x <= a] = 0
    idx = np.logical_and(a <= x, x <= (a + b) / 2.)
    y[idx] = 2. * ((x[idx] - a) / (b - a)) ** 2.
    idx = np.logical_and((a + b) / 2. <= x, x <= b)
    y[idx] = 1 - 2. * ((x[idx] - b) / (b - a)) ** 2.
    return y


def _zmf(x: npt.NDArray[np.float64], a: float, b: float) -> npt.NDArray[np.float64]:
    y = np.ones(len(x))
    idx = np.logical_and(a <= x, x < (a + b) / 2.)
    y[idx] = 1 - 2. * ((x[idx] - a) / (b - a)) ** 2.
    idx = np.logical_and((a + b) / 2. <= x, x <= b)
    y[idx] = 2. * ((x[idx] - b) / (b - a)) ** 2.
    y[x >= b] = 0
    return y


def membership(mf: str, params: Sequence[float], x: npt.NDArray[np.float64]
               ) -> npt.NDArray[np.float64]:
    """Return the membership function `mf` (:data:`MF_PARAMS`) with `params` sampled on `x`.

    The same values as ``skfuzzy.<mf>(x, ...)`` (parameters in skfuzzy's order), bit for bit;
    the parameters are not checked (:func:`parse_rules` does).
    """
    p = params
    if mf == "trimf":
        return _trimf(x, np.array(p))
    if mf == "trapmf":
        return _trapmf(x, np.array(p))
    if mf == "gaussmf":
        mean, sigma = p
        return np.exp(-((x - mean)**2.) / (2 * sigma**2.))
    if mf == "sigmf":
        b, c = p
        return 1. / (1. + np.exp(- c * (x - b)))
    if mf == "smf":
        return _smf(x, p[0], p[1])
    if mf == "zmf":
        return _zmf(x, p[0], p[1])
    raise ValueError(f"unknown membership function {mf!r}")


def _sample_mf(mf: str, params: tuple[float, ...], x: npt.NDArray[np.float64], source: str,
               line: int, name: str) -> npt.NDArray[np.float64]:
    """Return the membership function `mf` sampled on `x` as skfuzzy does, after checking params."""
    p = params
    where = f"term '{name}': {mf}"
    if mf == "trimf":
        if not p[0] <= p[1] <= p[2]:
            raise rule_error(source, line, f"{where} needs a <= b <= c, got {p}")
    elif mf == "trapmf":
        if not p[0] <= p[1] <= p[2] <= p[3]:
            raise rule_error(source, line, f"{where} needs a <= b <= c <= d, got {p}")
    elif mf == "gaussmf":
        if p[1] <= 0:
            raise rule_error(source, line, f"{where} needs sigma > 0, got {p[1]}")
    elif mf == "sigmf":
        if p[1] == 0:
            raise rule_error(source, line, f"{where} needs a non-zero slope c, got {p[1]}")
    elif not p[0] < p[1]:  # smf, zmf
        raise rule_error(source, line, f"{where} needs a < b, got {p}")
    y = membership(mf, p, x)
    y = np.asarray(y, dtype=np.float64)
    if not np.all(np.isfinite(y)) or y.max() <= 0.0:
        raise rule_error(source, line, f"{where} {p} is zero everywhere on the universe "
                                       f"[{x[0]:g}, {x[-1]:g}]")
    # The table compiler finds the cut crossings of each output term by bisection on its
    # rising and falling flanks, which needs a single hump.
    peak = int(np.argmax(y))
    last_peak = len(y) - 1 - int(np.argmax(y[::-1]))
    if np.any(np.diff(y[:peak + 1]) < 0) or np.any(np.diff(y[last_peak:]) > 0):
        raise rule_error(source, line, f"{where} {p} is not single-humped on the universe")
    return y


def _parse_universe(toks: list[str], source: str, line: int) -> tuple[float, float, float,
                                                                      npt.NDArray[np.float64]]:
    # toks: RANGE lo hi STEP step
    if (len(toks) != 5 or toks[0].lower() != "range" or toks[3].lower() != "step"):
        raise rule_error(source, line, "expected '<INPUT|OUTPUT> name RANGE lo hi STEP step'")
    lo = _number(toks[1], source, line, "RANGE lo")
    hi = _number(toks[2], source, line, "RANGE hi")
    step = _number(toks[4], source, line, "STEP")
    if not hi > lo:
        raise rule_error(source, line, f"RANGE needs lo < hi, got {lo:g} {hi:g}")
    if not step > 0:
        raise rule_error(source, line, f"STEP must be positive, got {step:g}")
    n = (hi - lo) / step
    if abs(n - round(n)) > 1e-6 * max(1.0, n):
        raise rule_error(source, line, f"STEP {step:g} does not divide RANGE {lo:g} {hi:g} evenly")
    if round(n) + 1 > _MAX_UNIVERSE:
        raise rule_error(source, line, f"universe of {round(n) + 1} points is too fine "
                                       f"(at most {_MAX_UNIVERSE})")
    universe = np.linspace(lo, hi, int(round(n)) + 1)
    return lo, hi, step, universe


def _tokenize(text: str) -> list[str]:
    return _TOKEN.findall(text)


class _CondParser:
    """Recursive descent over rule tokens: OR binds weaker than AND, NOT binds tightest."""

    def __init__(self, toks: list[str], source: str, line: int) -> None:
        self.toks, self.pos, self.source, self.line = toks, 0, source, line

    def peek(self) -> str | None:
        return self.toks[self.pos] if self.pos < len(self.toks) else None

    def take(self, expected: str | None = None, what: str | None = None) -> str:
        tok = self.peek()
        if tok is None:
            want = what or (f"'{expected.upper()}'" if expected else "more")
            raise rule_error(self.source, self.line, f"rule ends early: expected {want}")
        if expected is not None and tok.lower() != expected:
            raise rule_error(self.source, self.line, f"expected '{expected.upper()}', got '{tok}'")
        self.pos += 1
        return tok

    def name(self, what: str) -> str:
        tok = self.take(None, what)
        if not _IDENT.match(tok) or tok.lower() in _KEYWORDS:
            raise rule_error(self.source, self.line, f"expected {what}, got '{tok}'")
        return tok

    def disj(self) -> Cond:
        node = self.conj()
        while (self.peek() or "").lower() == "or":
            self.pos += 1
            node = ("or", node, self.conj())
        return node

    def conj(self) -> Cond:
        node = self.unary()
        while (self.peek() or "").lower() == "and":
            self.pos += 1
            node = ("and", node, self.unary())
        return node

    def unary(self) -> Cond:
        tok = self.peek()
        if tok is None:
            raise rule_error(self.source, self.line, "rule ends early: expected a condition")
        if tok.lower() == "not":
            self.pos += 1
            return ("not", self.unary())
        if tok == "(":
            self.pos += 1
            inner = self.disj()
            self.take(")")
            return inner
        var = self.name("a variable name")
        self.take("is")
        negate = False
        if (self.peek() or "").lower() == "not":
            self.pos += 1
            negate = True
        term = self.name("a term name")
        node: Cond = ("is", var, term)
        return ("not", node) if negate else node


def _parse_rule(body: str, source: str, line: int) -> tuple[Cond, str, str, float]:
    toks = _tokenize(body)
    p = _CondParser(toks, source, line)
    p.take("if")
    cond = p.disj()
    p.take("then")
    out = p.name("an output variable name")
    p.take("is")
    term = p.name("a term name")
    weight = 1.0
    if (p.peek() or "").lower() == "weight":
        p.pos += 1
        weight = _number(p.take(None, "a weight"), source, line, "WEIGHT")
        if not 0.0 <= weight <= 1.0:
            raise rule_error(source, line, f"WEIGHT must be in [0, 1], got {weight:g}")
    if p.peek() is not None:
        raise rule_error(source, line, f"unexpected '{p.peek()}' after the consequent")
    return cond, out, term, weight


def cond_vars(cond: Cond) -> list[tuple[str, str]]:
    """Return the ``(variable, term)`` pairs a rule condition tests, in order."""
    if cond[0] == "is":
        return [(cond[1], cond[2])]
    if cond[0] == "not":
        return cond_vars(cond[1])
    return cond_vars(cond[1]) + cond_vars(cond[2])


def parse_rules(text: str, source: str) -> RuleSet:
    """Return the rule set that the rules-file `text` describes.

    Parameters
    ----------
    text : str
        Rules file contents (syntax in ``docs/fuzzy-rules.md``).
    source : str
        Name of the file, used in error messages ``"<source>:<line>: <what>"``.

    Returns
    -------
    RuleSet
        Variables, rules and ``sha256`` (hex SHA-256 of `text` encoded as UTF-8).

    Raises
    ------
    ConfigError
        On a syntax error, an unknown variable or term, bad membership function parameters, a
        rule that uses an input its stage does not have, or a missing variable or stage.
    """
    sha = hashlib.sha256(text.encode("utf-8")).hexdigest()
    variables: dict[str, Variable] = {}
    pending: list[tuple[int, str]] = []
    current: Variable | None = None
    lines = text.splitlines()
    for lineno, raw in enumerate(lines, start=1):
        body = raw.split("#", 1)[0].strip()
        if not body:
            continue
        toks = body.split()
        head = toks[0].lower()
        if head in ("input", "output"):
            current = _declare(toks, variables, source, lineno)
            variables[current.name] = current
        elif head == "term":
            if current is None:
                raise rule_error(source, lineno, "TERM before any INPUT or OUTPUT declaration")
            term = _term(toks, current, source, lineno)
            current.terms[term.name] = term
        elif head == "if":
            pending.append((lineno, body))
        else:
            raise rule_error(source, lineno,
                             f"expected INPUT, OUTPUT, TERM or IF, got '{toks[0]}'")
    end = max(len(lines), 1)
    _check_variables(variables, source, end)
    rules = [_checked_rule(body, variables, source, lineno) for lineno, body in pending]
    for out in OUTPUTS:
        if not any(r.output == out for r in rules):
            raise rule_error(source, end, f"end of file: no rule gives '{out}'")
    return RuleSet(source, sha, variables, tuple(rules), len(lines))


def _declare(toks: list[str], variables: dict[str, Variable], source: str, lineno: int
             ) -> Variable:
    """Return the variable an ``INPUT``/``OUTPUT name RANGE lo hi STEP step`` line declares."""
    head = toks[0].lower()
    if len(toks) < 2:
        raise rule_error(source, lineno, f"expected a variable name after {toks[0]}")
    name = toks[1]
    allowed = INPUTS if head == "input" else OUTPUTS
    if name not in allowed:
        raise rule_error(source, lineno, f"unknown {head} variable '{name}' (expected one of "
                                         f"{', '.join(allowed)})")
    if name in variables:
        raise rule_error(source, lineno, f"variable '{name}' declared twice (first on line "
                                         f"{variables[name].line})")
    lo, hi, step, universe = _parse_universe(toks[2:], source, lineno)
    return Variable(name, head == "output", lo, hi, step, universe, {}, lineno)


def _term(toks: list[str], current: Variable, source: str, lineno: int) -> Term:
    """Return the term a ``TERM name mf params...`` line declares for variable `current`."""
    if len(toks) < 3:
        raise rule_error(source, lineno, "expected 'TERM name mf params...'")
    tname, mf = toks[1], toks[2].lower()
    if not _IDENT.match(tname) or tname.lower() in _KEYWORDS:
        raise rule_error(source, lineno, f"bad term name '{tname}'")
    if tname in current.terms:
        raise rule_error(source, lineno, f"term '{tname}' of '{current.name}' declared twice")
    if mf not in MF_PARAMS:
        raise rule_error(source, lineno, f"unknown membership function '{toks[2]}' (expected "
                                         f"one of {', '.join(MF_PARAMS)})")
    if len(toks) - 3 != MF_PARAMS[mf]:
        raise rule_error(source, lineno, f"{mf} takes {MF_PARAMS[mf]} parameters, got "
                                         f"{len(toks) - 3}")
    params = tuple(_number(t, source, lineno, f"{mf} parameter") for t in toks[3:])
    values = _sample_mf(mf, params, current.universe, source, lineno, tname)
    return Term(tname, mf, params, values, lineno)


def _check_variables(variables: dict[str, Variable], source: str, end: int) -> None:
    """Raise ConfigError unless every variable of both stages is declared with usable terms."""
    for name in INPUTS + OUTPUTS:
        if name not in variables:
            kind = "OUTPUT" if name in OUTPUTS else "INPUT"
            raise rule_error(source, end, f"end of file: {kind} '{name}' is not declared (the "
                                          f"gain stages need it)")
        if not variables[name].terms:
            raise rule_error(source, variables[name].line, f"variable '{name}' has no TERM")
    for name in ("count", "sensors"):
        if variables[name].lo < 0:
            raise rule_error(source, variables[name].line, f"'{name}' counts things: RANGE lo "
                                                           f"must be >= 0, got "
                                                           f"{variables[name].lo:g}")
    if math.ceil(variables["count"].hi) + 1 > MAX_COUNT_ROWS:
        raise rule_error(source, variables["count"].line,
                         f"'count' RANGE hi must be at most {MAX_COUNT_ROWS - 1}")


def _checked_rule(body: str, variables: dict[str, Variable], source: str, lineno: int) -> Rule:
    """Return the rule of an ``IF`` line, its variables and terms checked against `variables`."""
    stage_inputs = {"k_cred": STAGE1_INPUTS, "k_in": STAGE2_INPUTS}
    cond, out, term, weight = _parse_rule(body, source, lineno)
    if out not in OUTPUTS:
        raise rule_error(source, lineno, f"THEN '{out}': not an output (expected k_cred or k_in)")
    if term not in variables[out].terms:
        raise rule_error(source, lineno, f"unknown term '{term}' of '{out}' (expected one of "
                                         f"{', '.join(variables[out].terms)})")
    for var, vterm in cond_vars(cond):
        if var not in variables:
            raise rule_error(source, lineno, f"unknown variable '{var}'")
        if var not in stage_inputs[out]:
            raise rule_error(source, lineno, f"a rule for '{out}' cannot use '{var}' (its "
                                             f"inputs are {', '.join(stage_inputs[out])})")
        if vterm not in variables[var].terms:
            raise rule_error(source, lineno, f"unknown term '{vterm}' of '{var}' (expected one "
                                             f"of {', '.join(variables[var].terms)})")
    return Rule(cond, out, term, weight, lineno, body)

