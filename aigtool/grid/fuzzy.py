"""Fuzzy gains k_cred and k_in of the advanced inference grid (paper III-A, Fig. 1 and Fig. 2).

Two Mamdani stages, as in the paper's Fig. 1:

* stage 1: ``k_cred`` from (quality, motion, neighbourhood, count);
* stage 2: ``k_in`` from (k_cred, quality, count, age, sensors).

The rules and membership functions come from a plain text rules file (see
``docs/fuzzy-rules.md``); :func:`parse_rules` reads its text. :func:`direct_gains` evaluates it
with scikit-fuzzy's ``skfuzzy.control`` (slow, the reference); :func:`evaluate` is the same
Mamdani system (skfuzzy's sampled membership functions, min for AND, max aggregation, skfuzzy's
upsampled centroid) vectorised in numpy, equal to it up to rounding. The grid's hot path calls
the numba function :func:`k_gains` on a :class:`GainTable` that :func:`compile_gain_table`
builds with that evaluator: one slice per distinct (sensor quality, count[, n_sensors])
membership pattern, and over the two continuous inputs of each stage either exact 1D curves
(a *separable* stage, the default rules: area and moment of the output split into a part per
input) or a bilinear 2D grid (other rules).

This module does no file or terminal I/O; :mod:`aigtool.rules` loads rules files.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np
import numpy.typing as npt

from aigtool.errors import ConfigError

SENSOR_LASER = 0
SENSOR_IR = 1
SENSOR_FOOT = 2
SENSOR_SCANNER = 3
N_SENSOR_KINDS = 4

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
_MAX_COUNT_ROWS = 1000
_SENSOR_ROWS = N_SENSOR_KINDS + 1  # n_sensors is 0..4


# ---------------------------------------------------------------- parsed rules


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
    _skfuzzy: dict[Any, Any] = field(default_factory=dict, repr=False)

    def stage_rules(self, output: str) -> tuple[Rule, ...]:
        """Return the rules whose consequent is `output` ('k_cred' or 'k_in'), in file order."""
        return tuple(r for r in self.rules if r.output == output)


def _err(source: str, line: int, what: str) -> ConfigError:
    return ConfigError(f"{source}:{line}: {what}")


def _number(tok: str, source: str, line: int, what: str) -> float:
    try:
        value = float(tok)
    except ValueError:
        raise _err(source, line, f"{what}: expected a number, got '{tok}'") from None
    if not math.isfinite(value):
        raise _err(source, line, f"{what}: expected a finite number, got '{tok}'")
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
            raise _err(source, line, f"{where} needs a <= b <= c, got {p}")
    elif mf == "trapmf":
        if not p[0] <= p[1] <= p[2] <= p[3]:
            raise _err(source, line, f"{where} needs a <= b <= c <= d, got {p}")
    elif mf == "gaussmf":
        if p[1] <= 0:
            raise _err(source, line, f"{where} needs sigma > 0, got {p[1]}")
    elif mf == "sigmf":
        if p[1] == 0:
            raise _err(source, line, f"{where} needs a non-zero slope c, got {p[1]}")
    elif not p[0] < p[1]:  # smf, zmf
        raise _err(source, line, f"{where} needs a < b, got {p}")
    y = membership(mf, p, x)
    y = np.asarray(y, dtype=np.float64)
    if not np.all(np.isfinite(y)) or y.max() <= 0.0:
        raise _err(source, line, f"{where} {p} is zero everywhere on the universe "
                                 f"[{x[0]:g}, {x[-1]:g}]")
    # The table compiler finds the cut crossings of each output term by bisection on its
    # rising and falling flanks, which needs a single hump.
    peak = int(np.argmax(y))
    last_peak = len(y) - 1 - int(np.argmax(y[::-1]))
    if np.any(np.diff(y[:peak + 1]) < 0) or np.any(np.diff(y[last_peak:]) > 0):
        raise _err(source, line, f"{where} {p} is not single-humped on the universe")
    return y


def _parse_universe(toks: list[str], source: str, line: int) -> tuple[float, float, float,
                                                                      npt.NDArray[np.float64]]:
    # toks: RANGE lo hi STEP step
    if (len(toks) != 5 or toks[0].lower() != "range" or toks[3].lower() != "step"):
        raise _err(source, line, "expected '<INPUT|OUTPUT> name RANGE lo hi STEP step'")
    lo = _number(toks[1], source, line, "RANGE lo")
    hi = _number(toks[2], source, line, "RANGE hi")
    step = _number(toks[4], source, line, "STEP")
    if not hi > lo:
        raise _err(source, line, f"RANGE needs lo < hi, got {lo:g} {hi:g}")
    if not step > 0:
        raise _err(source, line, f"STEP must be positive, got {step:g}")
    n = (hi - lo) / step
    if abs(n - round(n)) > 1e-6 * max(1.0, n):
        raise _err(source, line, f"STEP {step:g} does not divide RANGE {lo:g} {hi:g} evenly")
    if round(n) + 1 > _MAX_UNIVERSE:
        raise _err(source, line, f"universe of {round(n) + 1} points is too fine "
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
            raise _err(self.source, self.line, f"rule ends early: expected {want}")
        if expected is not None and tok.lower() != expected:
            raise _err(self.source, self.line, f"expected '{expected.upper()}', got '{tok}'")
        self.pos += 1
        return tok

    def name(self, what: str) -> str:
        tok = self.take(None, what)
        if not _IDENT.match(tok) or tok.lower() in _KEYWORDS:
            raise _err(self.source, self.line, f"expected {what}, got '{tok}'")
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
            raise _err(self.source, self.line, "rule ends early: expected a condition")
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
            raise _err(source, line, f"WEIGHT must be in [0, 1], got {weight:g}")
    if p.peek() is not None:
        raise _err(source, line, f"unexpected '{p.peek()}' after the consequent")
    return cond, out, term, weight


def _cond_vars(cond: Cond) -> list[tuple[str, str]]:
    if cond[0] == "is":
        return [(cond[1], cond[2])]
    if cond[0] == "not":
        return _cond_vars(cond[1])
    return _cond_vars(cond[1]) + _cond_vars(cond[2])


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
            if len(toks) < 2:
                raise _err(source, lineno, f"expected a variable name after {toks[0]}")
            name = toks[1]
            allowed = INPUTS if head == "input" else OUTPUTS
            if name not in allowed:
                raise _err(source, lineno, f"unknown {head} variable '{name}' (expected one of "
                                           f"{', '.join(allowed)})")
            if name in variables:
                raise _err(source, lineno, f"variable '{name}' declared twice (first on line "
                                           f"{variables[name].line})")
            lo, hi, step, universe = _parse_universe(toks[2:], source, lineno)
            current = Variable(name, head == "output", lo, hi, step, universe, {}, lineno)
            variables[name] = current
        elif head == "term":
            if current is None:
                raise _err(source, lineno, "TERM before any INPUT or OUTPUT declaration")
            if len(toks) < 3:
                raise _err(source, lineno, "expected 'TERM name mf params...'")
            tname, mf = toks[1], toks[2].lower()
            if not _IDENT.match(tname) or tname.lower() in _KEYWORDS:
                raise _err(source, lineno, f"bad term name '{tname}'")
            if tname in current.terms:
                raise _err(source, lineno, f"term '{tname}' of '{current.name}' declared twice")
            if mf not in MF_PARAMS:
                raise _err(source, lineno, f"unknown membership function '{toks[2]}' (expected "
                                           f"one of {', '.join(MF_PARAMS)})")
            if len(toks) - 3 != MF_PARAMS[mf]:
                raise _err(source, lineno, f"{mf} takes {MF_PARAMS[mf]} parameters, got "
                                           f"{len(toks) - 3}")
            params = tuple(_number(t, source, lineno, f"{mf} parameter") for t in toks[3:])
            values = _sample_mf(mf, params, current.universe, source, lineno, tname)
            current.terms[tname] = Term(tname, mf, params, values, lineno)
        elif head == "if":
            pending.append((lineno, body))
        else:
            raise _err(source, lineno, f"expected INPUT, OUTPUT, TERM or IF, got '{toks[0]}'")

    end = max(len(lines), 1)
    for name in INPUTS + OUTPUTS:
        if name not in variables:
            kind = "OUTPUT" if name in OUTPUTS else "INPUT"
            raise _err(source, end, f"end of file: {kind} '{name}' is not declared (the gain "
                                    f"stages need it)")
        if not variables[name].terms:
            raise _err(source, variables[name].line, f"variable '{name}' has no TERM")
    for name in ("count", "sensors"):
        if variables[name].lo < 0:
            raise _err(source, variables[name].line, f"'{name}' counts things: RANGE lo must "
                                                     f"be >= 0, got {variables[name].lo:g}")
    if math.ceil(variables["count"].hi) + 1 > _MAX_COUNT_ROWS:
        raise _err(source, variables["count"].line,
                   f"'count' RANGE hi must be at most {_MAX_COUNT_ROWS - 1}")

    rules: list[Rule] = []
    stage_inputs = {"k_cred": STAGE1_INPUTS, "k_in": STAGE2_INPUTS}
    for lineno, body in pending:
        cond, out, term, weight = _parse_rule(body, source, lineno)
        if out not in OUTPUTS:
            raise _err(source, lineno, f"THEN '{out}': not an output (expected k_cred or k_in)")
        if term not in variables[out].terms:
            raise _err(source, lineno, f"unknown term '{term}' of '{out}' (expected one of "
                                       f"{', '.join(variables[out].terms)})")
        for var, vterm in _cond_vars(cond):
            if var not in variables:
                raise _err(source, lineno, f"unknown variable '{var}'")
            if var not in stage_inputs[out]:
                raise _err(source, lineno, f"a rule for '{out}' cannot use '{var}' (its inputs "
                                           f"are {', '.join(stage_inputs[out])})")
            if vterm not in variables[var].terms:
                raise _err(source, lineno, f"unknown term '{vterm}' of '{var}' (expected one "
                                           f"of {', '.join(variables[var].terms)})")
        rules.append(Rule(cond, out, term, weight, lineno, body))
    for out in OUTPUTS:
        if not any(r.output == out for r in rules):
            raise _err(source, end, f"end of file: no rule gives '{out}'")
    return RuleSet(source, sha, variables, tuple(rules), len(lines))


# ---------------------------------------------------------------- vectorised Mamdani


def _memberships(var: Variable, x: npt.NDArray[np.float64]) -> dict[str, npt.NDArray[np.float64]]:
    """Return each term's membership of the crisp values `x`, as skfuzzy.control computes it."""
    # skfuzzy.control clips crisp inputs to the universe, then interpolates the sampled mf.
    xc = np.clip(x, var.universe[0], var.universe[-1])
    return {name: np.interp(xc, var.universe, t.values, left=0.0, right=0.0)
            for name, t in var.terms.items()}


def _firing(cond: Cond, mu: dict[str, dict[str, npt.NDArray[np.float64]]]
            ) -> npt.NDArray[np.float64]:
    kind = cond[0]
    if kind == "is":
        return mu[cond[1]][cond[2]]
    if kind == "not":
        return 1.0 - _firing(cond[1], mu)
    a, b = _firing(cond[1], mu), _firing(cond[2], mu)
    return np.fmin(a, b) if kind == "and" else np.fmax(a, b)


class _Defuzzifier:
    """Centroid of the max-aggregated, min-clipped output terms, exactly as skfuzzy.control.

    skfuzzy.control (``CrispValueCalculator.find_memberships`` and ``defuzz.centroid``)
    upsamples the output universe with the points where each fired term's sampled mf crosses
    its cut level, evaluates max_j min(cut_j, mf_j) at every point of that union and integrates
    the piecewise linear curve through them exactly. Here the universe part is a matrix
    product, and the few crossing points of each row are merged in by local corrections of the
    universe intervals they fall into, so nothing of size rows x universe is ever sorted.
    """

    def __init__(self, var: Variable) -> None:
        x = var.universe
        self.x = x
        self.mfs = np.stack([t.values for t in var.terms.values()])  # (T, n)
        n = len(x)
        dx = np.diff(x)
        self.peak_first = np.argmax(self.mfs, axis=1)
        self.peak_last = n - 1 - np.argmax(self.mfs[:, ::-1], axis=1)
        self.mf_max = self.mfs.max(axis=1)
        # columns where a term can be non-zero, widened by one so its zero neighbours count
        self.support = []
        for mf in self.mfs:
            nz = np.flatnonzero(mf > 0)
            self.support.append(slice(max(int(nz[0]) - 1, 0), min(int(nz[-1]) + 2, n)))
        # slope of every term on every universe interval, for values at the crossing points
        self.slope = np.diff(self.mfs, axis=1) / dx  # (T, n-1)

    def _crossings(self, j: int, cut: npt.NDArray[np.float64]
                   ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64],
                              npt.NDArray[np.float64], npt.NDArray[np.int64]]:
        """Return (x_rise, seg_rise, x_fall, seg_fall) of term j at levels `cut` (NaN: none).

        As skfuzzy's ``_interp_universe_fast``: the universe intervals where ``mf >= cut``
        changes, with the crossing abscissa interpolated linearly in that interval.
        """
        x, mf = self.x, self.mfs[j]
        n = len(x)
        p, q = int(self.peak_first[j]), int(self.peak_last[j])
        # skfuzzy's zero cut only adds universe points again: nothing to merge
        valid = (cut > 0) & (cut <= self.mf_max[j])
        first = np.searchsorted(mf[:p + 1], cut, side="left")  # first index with mf >= cut
        last = q + np.searchsorted(-mf[q:], -cut, side="right") - 1  # last index with mf >= cut
        out = []
        for seg, ok in ((first - 1, valid & (first >= 1)), (last, valid & (last <= n - 2))):
            ii = np.where(ok, seg, 0)
            with np.errstate(invalid="ignore", divide="ignore"):
                xc = x[ii] + (cut - mf[ii]) * (x[ii + 1] - x[ii]) / (mf[ii + 1] - mf[ii])
            out.append(np.where(ok, xc, np.nan))
            out.append(ii)
        return out[0], out[1], out[2], out[3]

    def integrals(self, cuts: npt.NDArray[np.float64], used: npt.NDArray[np.bool_],
                  region: npt.NDArray[np.int64] | None = None, n_regions: int = 1
                  ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Return (area, moment) of the aggregated output, each of shape (M, n_regions).

        `cuts` (M, T): cut level of each term; ``used[j]``: term j is some rule's consequent.
        `region` (n-1,) assigns each universe interval to a region (default: all to 0); the
        centroid is ``moment.sum(1) / area.sum(1)``.
        """
        x = self.x
        m_rows = cuts.shape[0]
        if region is None:
            region = np.zeros(len(x) - 1, dtype=np.int64)
        dx = np.diff(x)
        # area and first moment of the piecewise linear curve through (x_i, F_i) are linear in
        # F: per region, weights of each universe point
        w_area = np.zeros((len(x), n_regions))
        w_mom = np.zeros((len(x), n_regions))
        for r in range(n_regions):
            sel = region == r
            np.add.at(w_area[:, r], np.flatnonzero(sel), dx[sel] / 2)
            np.add.at(w_area[:, r], np.flatnonzero(sel) + 1, dx[sel] / 2)
            np.add.at(w_mom[:, r], np.flatnonzero(sel), (dx * (2 * x[:-1] + x[1:]) / 6)[sel])
            np.add.at(w_mom[:, r], np.flatnonzero(sel) + 1, (dx * (x[:-1] + 2 * x[1:]) / 6)[sel])
        terms = [j for j in range(len(self.mfs)) if used[j]]
        F = np.zeros((m_rows, len(x)))
        for j in terms:
            sl = self.support[j]
            np.maximum(F[:, sl], np.minimum(cuts[:, j:j + 1], self.mfs[j, sl]), out=F[:, sl])
        area = F @ w_area
        mom = F @ w_mom
        xs, segs = [], []
        for j in terms:
            xr, sr, xf, sf = self._crossings(j, cuts[:, j])
            xs += [xr, xf]
            segs += [sr, sf]
        if not xs:
            return area, mom
        cx = np.stack(xs, axis=1)
        cs = np.stack(segs, axis=1)
        order = np.argsort(np.where(np.isnan(cx), np.inf, cx), axis=1, kind="stable")
        cx = np.take_along_axis(cx, order, axis=1)
        cs = np.take_along_axis(cs, order, axis=1)
        valid = ~np.isnan(cx)
        cx = np.where(valid, cx, x[cs])
        # the aggregated curve at the crossing points (skfuzzy: interp_membership on the
        # universe), each term interpolated inside the interval the point lies in
        x0 = x[cs]
        fc = np.zeros_like(cx)
        for j in terms:
            mfj = self.mfs[j][cs] + (cx - x0) * self.slope[j][cs]
            np.maximum(fc, np.minimum(cuts[:, j:j + 1], mfj), out=fc)
        rows = np.arange(m_rows)[:, None]
        xa, xb = x0, x[cs + 1]
        fa, fb = F[rows, cs], F[rows, cs + 1]
        false_col = np.zeros((m_rows, 1), bool)
        same_prev = np.concatenate(
            [false_col, valid[:, :-1] & valid[:, 1:] & (cs[:, :-1] == cs[:, 1:])], axis=1)
        same_next = np.concatenate([same_prev[:, 1:], false_col], axis=1)
        start = valid & ~same_prev
        end = valid & ~same_next
        mid = valid & same_prev
        cprev = np.concatenate([cx[:, :1], cx[:, :-1]], axis=1)
        fprev = np.concatenate([fc[:, :1], fc[:, :-1]], axis=1)

        def trap(x1: Any, f1: Any, x2: Any, f2: Any) -> tuple[Any, Any]:
            w = x2 - x1
            return w * (f1 + f2) / 2, w * (f1 * (2 * x1 + x2) + f2 * (x1 + 2 * x2)) / 6

        # an interval holding crossings: replace its trapezoid by the polyline through them
        a_full, m_full = trap(xa, fa, xb, fb)
        a_head, m_head = trap(xa, fa, cx, fc)
        a_tail, m_tail = trap(cx, fc, xb, fb)
        a_mid, m_mid = trap(cprev, fprev, cx, fc)
        da = (np.where(start, a_head - a_full, 0.0) + np.where(mid, a_mid, 0.0)
              + np.where(end, a_tail, 0.0))
        dm = (np.where(start, m_head - m_full, 0.0) + np.where(mid, m_mid, 0.0)
              + np.where(end, m_tail, 0.0))
        reg = region[cs]
        for r in range(n_regions):
            sel = reg == r
            area[:, r] += np.where(sel, da, 0.0).sum(axis=1)
            mom[:, r] += np.where(sel, dm, 0.0).sum(axis=1)
        return area, mom


def _stage_cuts(rules: RuleSet, output: str, inputs: dict[str, npt.NDArray[np.float64]]
                ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """Return (cuts (M, T), used (T,)): each output term's accumulated activation."""
    var = rules.variables[output]
    tidx = {name: j for j, name in enumerate(var.terms)}
    used = np.zeros(len(tidx), bool)
    m_rows = len(next(iter(inputs.values())))
    mu = {name: _memberships(rules.variables[name], x) for name, x in inputs.items()}
    cuts = np.zeros((m_rows, len(tidx)))
    for r in rules.stage_rules(output):
        j = tidx[r.term]
        used[j] = True
        cuts[:, j] = np.fmax(cuts[:, j], _firing(r.cond, mu) * r.weight)
    return cuts, used


def _defuzzifier(rules: RuleSet, output: str) -> _Defuzzifier:
    d = rules._skfuzzy.get(("defuzz", output))
    if d is None:
        d = _Defuzzifier(rules.variables[output])
        rules._skfuzzy[("defuzz", output)] = d
    return d


def _stage_integrals(rules: RuleSet, output: str, inputs: dict[str, npt.NDArray[np.float64]],
                     region: npt.NDArray[np.int64] | None = None, n_regions: int = 1,
                     chunk: int = 2048) -> tuple[npt.NDArray[np.float64],
                                                 npt.NDArray[np.float64]]:
    """Return (area, moment), shape (M, n_regions), of `output` for crisp input arrays (M,).

    Raises ConfigError where no rule gives the output a non-zero membership.
    """
    defuzz = _defuzzifier(rules, output)
    m_total = len(next(iter(inputs.values())))
    area = np.empty((m_total, n_regions))
    mom = np.empty((m_total, n_regions))
    for s in range(0, m_total, chunk):
        sl = slice(s, min(s + chunk, m_total))
        cuts, used = _stage_cuts(rules, output, {k: v[sl] for k, v in inputs.items()})
        area[sl], mom[sl] = defuzz.integrals(cuts, used, region, n_regions)
    total = area.sum(axis=1)
    if np.any(total <= 0):
        m = int(np.argmax(total <= 0))
        where = ", ".join(f"{k}={float(v[m]):g}" for k, v in inputs.items())
        raise _err(rules.source, rules.variables[output].line,
                   f"no rule gives '{output}' a non-zero membership at {where}")
    return area, mom


def _stage_eval(rules: RuleSet, output: str, inputs: dict[str, npt.NDArray[np.float64]]
                ) -> npt.NDArray[np.float64]:
    """Return the defuzzified (centroid) `output` for crisp input arrays (all of shape (M,))."""
    area, mom = _stage_integrals(rules, output, inputs)
    return mom[:, 0] / area[:, 0]


def evaluate(rules: RuleSet, quality: npt.ArrayLike, motion: npt.ArrayLike,
             neigh: npt.ArrayLike, count: npt.ArrayLike, age_ms: npt.ArrayLike,
             n_sensors: npt.ArrayLike) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Return (k_cred, k_in) arrays evaluated by the vectorised Mamdani system (no table).

    All inputs broadcast to one shape; the result is float64 of that shape. Equal to
    :func:`direct_gains` up to rounding (about 1e-12).
    """
    arrs = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in
                                 (quality, motion, neigh, count, age_ms, n_sensors)))
    shape = arrs[0].shape
    q, m, n, c, a, s = (x.ravel() for x in arrs)
    k_cred = _stage_eval(rules, "k_cred", {"quality": q, "motion": m, "neighbourhood": n,
                                           "count": c})
    k_in = _stage_eval(rules, "k_in", {"k_cred": k_cred, "quality": q, "count": c, "age": a,
                                       "sensors": s})
    return k_cred.reshape(shape), k_in.reshape(shape)


# ---------------------------------------------------------------- skfuzzy reference


def _skfuzzy_systems(rules: RuleSet) -> dict[str, Any]:
    cached = rules._skfuzzy.get("systems")
    if cached is not None:
        return cached
    from skfuzzy import control as ctrl

    systems: dict[str, Any] = {}
    for output, stage_in in (("k_cred", STAGE1_INPUTS), ("k_in", STAGE2_INPUTS)):
        ants: dict[str, Any] = {}
        for name in stage_in:
            v = rules.variables[name]
            ant = ctrl.Antecedent(v.universe, name)
            for t in v.terms.values():
                ant[t.name] = t.values
            ants[name] = ant
        v = rules.variables[output]
        cons = ctrl.Consequent(v.universe, output, defuzzify_method="centroid")
        for t in v.terms.values():
            cons[t.name] = t.values

        def build(cond: Cond, ants: dict[str, Any] = ants) -> Any:
            if cond[0] == "is":
                return ants[cond[1]][cond[2]]
            if cond[0] == "not":
                return ~build(cond[1], ants)
            if cond[0] == "and":
                return build(cond[1], ants) & build(cond[2], ants)
            return build(cond[1], ants) | build(cond[2], ants)

        sk_rules = []
        used_inputs: set[str] = set()
        for r in rules.stage_rules(output):
            consequent = cons[r.term] if r.weight == 1.0 else cons[r.term] % float(r.weight)
            sk_rules.append(ctrl.Rule(build(r.cond), consequent, label=f"line {r.line}"))
            used_inputs.update(v for v, _ in _cond_vars(r.cond))
        # skfuzzy's array mode fails on a term no rule fires into: give each such term a rule
        # of weight 0, which contributes a zero cut and so changes no result
        for t in v.terms.values():
            if not any(r.term == t.name for r in rules.stage_rules(output)):
                anchor = rules.stage_rules(output)[0].cond
                sk_rules.append(ctrl.Rule(build(anchor), cons[t.name] % 0.0,
                                          label=f"unused term {t.name}"))
        systems[output] = (ctrl.ControlSystem(sk_rules), sorted(used_inputs))
    rules._skfuzzy["systems"] = systems
    return systems


def direct_gains(rules: RuleSet, quality: Any, motion: Any, neigh: Any, count: Any,
                 age_ms: Any, n_sensors: Any) -> tuple[Any, Any]:
    """Return (k_cred, k_in) computed by scikit-fuzzy's ControlSystemSimulation (reference).

    Arguments as for :func:`k_gains`, with the sensor quality in [0, 1] instead of a kind.
    Scalars give floats. Arrays (broadcast to one shape) give float64 arrays of that shape,
    computed in skfuzzy's array mode (one rule pass for all points). Slow (about 20 ms per
    rule pass): for tests and checks, never for the grid's hot path.
    """
    from skfuzzy import control as ctrl
    from skfuzzy.control.exceptions import EmptyMembershipError, NoTermMembershipsError
    from skfuzzy.defuzzify import EmptyMembershipError as DefuzzEmptyMembershipError

    _SKFUZZY_EMPTY = (EmptyMembershipError, NoTermMembershipsError, DefuzzEmptyMembershipError)
    systems = _skfuzzy_systems(rules)
    vals = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in
                                 (quality, motion, neigh, count, age_ms, n_sensors)))
    scalar = vals[0].ndim == 0
    names = ("quality", "motion", "neighbourhood", "count", "age", "sensors")
    crisp = {n: v.ravel() for n, v in zip(names, vals, strict=True)}
    n_pts = len(crisp["quality"])
    array_mode = not scalar
    out: dict[str, npt.NDArray[np.float64]] = {}
    for output in OUTPUTS:
        system, used = systems[output]
        res = np.empty(n_pts)
        points = [slice(None)] if array_mode else [slice(i, i + 1) for i in range(n_pts)]
        for pts in points:
            sim = ctrl.ControlSystemSimulation(system, cache=False)
            for name in used:
                v = out["k_cred"][pts] if name == "k_cred" else crisp[name][pts]
                sim.input[name] = v if array_mode else float(v[0])
            try:
                with warnings.catch_warnings():
                    # skfuzzy 0.5 calls np.maximum with a positional out argument
                    warnings.simplefilter("ignore", DeprecationWarning)
                    sim.compute()
            except _SKFUZZY_EMPTY:
                sim.output.pop(output, None)
            if output not in sim.output:
                k = pts.start or 0
                where = ", ".join(f"{n}={crisp[n][k]:g}" for n in names if n in used)
                raise _err(rules.source, rules.variables[output].line,
                           f"no rule gives '{output}' a non-zero membership at {where}")
            res[pts] = sim.output[output]
        out[output] = res
    if scalar:
        return float(out["k_cred"][0]), float(out["k_in"][0])
    return out["k_cred"].reshape(vals[0].shape), out["k_in"].reshape(vals[0].shape)


# ---------------------------------------------------------------- compiled table

#: Interpolation error (in the gain) the separable table refines every 1D knot interval to,
#: at its midpoint, against the exact Mamdani evaluation.
TABLE_TOLERANCE = 2.0e-5
#: Knots per axis of the 2D fallback table (rules that are not separable, see below).
TENSOR_KNOTS = 65
#: Error (in the gain) the uniform resampling of the exact 1D curves may add at their knots.
TABLE_TOLERANCE_UNIFORM = 4e-4
_UNIFORM_MAX = 8193
_MIN_WIDTH = 1e-9  # relative to the axis span: narrower intervals are not split further
TABLE_FORMAT = 3
_STAGES = (("k_cred", ("motion", "neighbourhood")), ("k_in", ("k_cred", "age")))


def separable_regions(rules: RuleSet, output: str, axes: tuple[str, str]
                      ) -> npt.NDArray[np.int64] | None:
    """Return the region (0: axes[0], 1: axes[1], 2: neither) of each output universe interval.

    A stage is *separable* when no rule uses both continuous inputs and no universe interval
    of the output has non-zero terms driven by both. Its area and first moment then split
    exactly into a part depending only on axes[0], one only on axes[1] and a constant, and
    the table stores them as 1D functions. Returns None if the stage is not separable.
    """
    var = rules.variables[output]
    names = list(var.terms)
    drivers: dict[str, set[str]] = {t: set() for t in names}
    for r in rules.stage_rules(output):
        cont = {v for v, _ in _cond_vars(r.cond) if v in axes}
        if len(cont) > 1:
            return None
        drivers[r.term] |= cont
    mfs = np.stack([var.terms[t].values for t in names])
    nz = (mfs[:, :-1] > 0) | (mfs[:, 1:] > 0)  # (T, n-1)
    region = np.full(nz.shape[1], 2, dtype=np.int64)
    for i in range(nz.shape[1]):
        used = set().union(*(drivers[names[j]] for j in np.flatnonzero(nz[:, i])))
        if len(used) > 1:
            return None
        if used:
            region[i] = axes.index(used.pop())
    return region


@dataclass(frozen=True, eq=False)
class StageTable:
    """One compiled stage (k_cred over motion x neighbourhood, or k_in over k_cred x age).

    Attributes
    ----------
    separable : bool
        True: ``out = (mom0 + M_a(a) + M_b(b)) / (area0 + A_a(a) + A_b(b))`` from 1D tables
        on uniform knots; False: bilinear on a uniform 2D grid (`grid`).
    values_a, values_b : ndarray, float64, shape (slices, 2, n_a) and (slices, 2, n_b)
        (area, moment) of the region of the first / second axis at its uniform knots.
    const : ndarray, float64, shape (slices, 2)
        (area, moment) of the region that depends on neither axis.
    axis : ndarray, float64, shape (2, 3)
        (start, end, knot intervals per unit) of each axis.
    grid : ndarray, float64, shape (slices, n_a, n_b)
        Values on a uniform 2D grid (shape (0, 2, 2) if separable).
    error_estimate : float
        Largest interpolation error of the gain the compiler measured.
    """

    separable: bool
    values_a: npt.NDArray[np.float64]
    values_b: npt.NDArray[np.float64]
    const: npt.NDArray[np.float64]
    axis: npt.NDArray[np.float64]
    grid: npt.NDArray[np.float64]
    error_estimate: float


# Layout of the int buffer of a GainTable (the float buffer holds the numbers):
#   0 format, 1 kinds, 2 counts, 3 sensor rows, 4 offset of cred_slice, 5 offset of
#   gain_slice (both in the int buffer), 6 and 7 offsets of the two stage headers. A stage
#   header holds 0 separable, 1 slices, 2 n_a, 3 n_b, then float-buffer offsets of
#   4 values_a, 5 values_b, 6 const, 7 axis, 8 grid, and 9, 10 the grid's shape[1:].
_HEAD = 8
_STAGE_HEAD = 11


def _pack(cred_slice: npt.NDArray[np.int64], gain_slice: npt.NDArray[np.int64],
          stages: Sequence[StageTable]) -> tuple[npt.NDArray[np.float64],
                                                 npt.NDArray[np.int64]]:
    """Return (float buffer, int buffer): the whole table in two flat arrays for k_gains.

    Two flat arrays instead of a tuple of many: numba reference-counts every array it
    unpacks from a tuple, which on a per-cell call costs more than the lookup itself.
    """
    ints: list[npt.NDArray[np.int64]] = [np.zeros(_HEAD + 2 * _STAGE_HEAD, dtype=np.int64)]
    flts: list[npt.NDArray[np.float64]] = []
    sizes = [ints[0].size, 0]

    def put(a: npt.NDArray[Any], to_int: bool) -> int:
        k = 0 if to_int else 1
        off = sizes[k]
        arr = np.ascontiguousarray(a, dtype=np.int64 if to_int else np.float64).ravel()
        (ints if to_int else flts).append(arr)  # type: ignore[arg-type]
        sizes[k] += arr.size
        return off

    head = ints[0]
    head[:6] = [TABLE_FORMAT, cred_slice.shape[0], cred_slice.shape[1], gain_slice.shape[2],
                put(cred_slice, True), put(gain_slice, True)]
    for k, st in enumerate(stages):
        base = _HEAD + k * _STAGE_HEAD
        head[6 + k] = base
        head[base:base + _STAGE_HEAD] = [
            1 if st.separable else 0, st.const.shape[0], st.values_a.shape[2],
            st.values_b.shape[2], put(st.values_a, False), put(st.values_b, False),
            put(st.const, False), put(st.axis, False), put(st.grid, False),
            st.grid.shape[1], st.grid.shape[2]]
    return np.concatenate(flts), np.concatenate(ints)


def _unpack(fbuf: npt.NDArray[np.float64], ibuf: npt.NDArray[np.int64]
            ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], list[StageTable]]:
    """Return (cred_slice, gain_slice, stages) from the buffers; ValueError if inconsistent.

    Checks everything :func:`k_gains` relies on, so a corrupt cache file cannot make it read
    outside the buffers.
    """
    def take(buf: npt.NDArray[Any], off: int, shape: tuple[int, ...]) -> npt.NDArray[Any]:
        size = math.prod(shape)
        if off < 0 or min(shape) < 0 or off + size > len(buf):
            raise ValueError("table offset out of range")
        return buf[off:off + size].reshape(shape)

    if len(ibuf) < _HEAD + 2 * _STAGE_HEAD or ibuf[0] != TABLE_FORMAT:
        raise ValueError("not a gain table buffer of this version")
    kinds, counts, srows = (int(v) for v in ibuf[1:4])
    if kinds != N_SENSOR_KINDS or srows != _SENSOR_ROWS or not 1 <= counts <= _MAX_COUNT_ROWS:
        raise ValueError("unexpected table dimensions")
    cred_slice = take(ibuf, int(ibuf[4]), (kinds, counts))
    gain_slice = take(ibuf, int(ibuf[5]), (kinds, counts, srows))
    stages = []
    for k, smap in enumerate((cred_slice, gain_slice)):
        base = int(ibuf[6 + k])
        if base != _HEAD + k * _STAGE_HEAD:
            raise ValueError("bad stage header offset")
        h = [int(v) for v in ibuf[base:base + _STAGE_HEAD]]
        sep, n_sl = h[0] == 1, h[1]
        if h[0] not in (0, 1) or n_sl < 1 or min(h[2], h[3], h[9], h[10]) < 2:
            raise ValueError("bad stage header")
        if np.any(smap < 0) or np.any(smap >= n_sl):
            raise ValueError("slice index out of range")
        st = StageTable(sep, take(fbuf, h[4], (n_sl, 2, h[2])), take(fbuf, h[5], (n_sl, 2, h[3])),
                        take(fbuf, h[6], (n_sl, 2)), take(fbuf, h[7], (2, 3)),
                        take(fbuf, h[8], (0 if sep else n_sl, h[9], h[10])), 0.0)
        for a in (st.values_a, st.values_b, st.const, st.axis, st.grid):
            if not np.all(np.isfinite(a)):
                raise ValueError("non-finite values")
        if np.any(st.axis[:, 1] <= st.axis[:, 0]) or np.any(st.axis[:, 2] <= 0):
            raise ValueError("bad axis")
        stages.append(st)
    return cred_slice, gain_slice, stages


@dataclass(frozen=True, eq=False)
class GainTable:
    """The gains k_cred and k_in tabulated from a rule set for the configured sensor qualities.

    The integer inputs (count 0..count_top, larger counts clamped; n_sensors 0..4) and the
    sensor kind select exact slices, equal slices stored once; each stage interpolates only
    over its two continuous inputs (see :class:`StageTable`). Everything lives in two flat
    arrays, `fbuf` (float64) and `ibuf` (int64), which are what :func:`k_gains` reads.

    Attributes
    ----------
    rules_sha256 : str
        SHA-256 of the rules text the table was compiled from.
    qualities : tuple of float
        Quality of each sensor kind (index = ``SENSOR_*``), length ``N_SENSOR_KINDS``.
    fbuf, ibuf : ndarray
        The packed table (layout: ``_pack``).
    error_estimate : tuple of float
        Largest interpolation error the compiler measured at midpoints, for (k_cred, k_in).
    """

    rules_sha256: str
    qualities: tuple[float, ...]
    fbuf: npt.NDArray[np.float64]
    ibuf: npt.NDArray[np.int64]
    error_estimate: tuple[float, float]

    @property
    def kernel_args(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
        """Return the arguments to pass unchanged as ``args`` into :func:`k_gains`."""
        return (self.fbuf, self.ibuf)

    @property
    def nbytes(self) -> int:
        """Return the size of the table in bytes."""
        return int(self.fbuf.nbytes + self.ibuf.nbytes)

    def stages(self) -> list[StageTable]:
        """Return the two stages (k_cred, k_in) as structured views of the buffers."""
        return _unpack(self.fbuf, self.ibuf)[2]

    def to_bytes(self) -> bytes:
        """Return the table as deterministic bytes: a JSON header line, then both buffers."""
        payload = (np.ascontiguousarray(self.fbuf, dtype="<f8").tobytes()
                   + np.ascontiguousarray(self.ibuf, dtype="<i8").tobytes())
        head = {"format": TABLE_FORMAT, "rules_sha256": self.rules_sha256,
                "qualities": list(self.qualities), "error_estimate": list(self.error_estimate),
                "fbuf": len(self.fbuf), "ibuf": len(self.ibuf),
                "payload_sha256": hashlib.sha256(payload).hexdigest()}
        return json.dumps(head, sort_keys=True, separators=(",", ":")).encode() + b"\n" + payload

    @classmethod
    def from_bytes(cls, data: bytes) -> GainTable:
        """Return the table encoded by :meth:`to_bytes`; ValueError if `data` is not one."""
        nl = data.find(b"\n")
        if nl < 0:
            raise ValueError("no header line")
        try:
            head = json.loads(data[:nl])
            if head["format"] != TABLE_FORMAT:
                raise ValueError(f"format {head['format']}, expected {TABLE_FORMAT}")
            nf, ni = int(head["fbuf"]), int(head["ibuf"])
            if nf < 0 or ni < 0 or len(data) != nl + 1 + 8 * (nf + ni):
                raise ValueError("wrong payload length")
            if hashlib.sha256(data[nl + 1:]).hexdigest() != head["payload_sha256"]:
                raise ValueError("payload checksum mismatch")
            fbuf = np.frombuffer(data, dtype="<f8", count=nf, offset=nl + 1).astype(np.float64)
            ibuf = np.frombuffer(data, dtype="<i8", count=ni,
                                 offset=nl + 1 + 8 * nf).astype(np.int64)
            table = cls(str(head["rules_sha256"]), tuple(float(q) for q in head["qualities"]),
                        fbuf, ibuf, (float(head["error_estimate"][0]),
                                     float(head["error_estimate"][1])))
        except (KeyError, TypeError, IndexError, json.JSONDecodeError,
                UnicodeDecodeError) as exc:
            raise ValueError(f"bad gain table: {exc}") from None
        if len(table.qualities) != N_SENSOR_KINDS:
            raise ValueError("bad qualities")
        _unpack(fbuf, ibuf)
        return table


_TABLE_CACHE: dict[tuple[str, tuple[float, ...]], GainTable] = {}


def _mu_key(rules: RuleSet, names: Sequence[str], values: Sequence[float]) -> bytes:
    parts = [np.array([float(m[0]) for m in
                       _memberships(rules.variables[name], np.array([val])).values()])
             for name, val in zip(names, values, strict=True)]
    return np.concatenate(parts).tobytes() if parts else b""


def _slices(rules: RuleSet, output: str, combos: list[dict[str, float]]
            ) -> tuple[list[dict[str, float]], list[int]]:
    """Return (one representative per distinct slice, slice index of each combo).

    A stage depends on its discrete inputs only through their memberships, so combos with
    equal memberships of the variables the stage's rules use share one slice.
    """
    used = {v for r in rules.stage_rules(output) for v, _ in _cond_vars(r.cond)}
    names = [n for n in ("quality", "count", "sensors") if n in used and n in combos[0]]
    first: dict[bytes, int] = {}
    reps: list[dict[str, float]] = []
    index = []
    for combo in combos:
        k = _mu_key(rules, names, [combo[n] for n in names])
        if k not in first:
            first[k] = len(reps)
            reps.append(combo)
        index.append(first[k])
    return reps, index


def _inputs(fixed: list[dict[str, float]], which: npt.NDArray[np.int64],
            extra: dict[str, npt.NDArray[np.float64]]) -> dict[str, npt.NDArray[np.float64]]:
    out = {name: np.array([fixed[s][name] for s in which]) for name in fixed[0]}
    out.update(extra)
    return out


def _separable_stage(rules: RuleSet, output: str, axes: tuple[str, str],
                     fixed: list[dict[str, float]], region: npt.NDArray[np.int64]
                     ) -> StageTable:
    """Return the 1D tables of a separable stage, refined adaptively per slice and axis.

    The knots start at the axis variable's universe points (where its membership functions
    bend) and an interval is halved while linear interpolation at its midpoint misses the
    exact (area, moment) by more than TABLE_TOLERANCE times the slice's smallest total area,
    which bounds the error of the gain itself.
    """
    n_sl = len(fixed)
    lo = [float(rules.variables[a].universe[0]) for a in axes]
    hi = [float(rules.variables[a].universe[-1]) for a in axes]
    every = np.arange(n_sl)

    def eval_axis(ax: int, which: npt.NDArray[np.int64], x: npt.NDArray[np.float64]
                  ) -> npt.NDArray[np.float64]:
        # (area, moment) of axis ax's region, shape (P, 2); the other axis does not matter
        other = np.full(len(x), lo[1 - ax])
        xa, xb = (x, other) if ax == 0 else (other, x)
        area, mom = _stage_integrals(rules, output,
                                     _inputs(fixed, which, {axes[0]: xa, axes[1]: xb}),
                                     region, 3)
        return np.stack([area[:, ax], mom[:, ax]], axis=1)

    area, mom = _stage_integrals(rules, output, _inputs(fixed, every, {
        axes[0]: np.full(n_sl, lo[0]), axes[1]: np.full(n_sl, lo[1])}), region, 3)
    const = np.stack([area[:, 2], mom[:, 2]], axis=1)
    points: list[list[dict[float, npt.NDArray[np.float64]]]] = []
    for ax in range(2):
        u = rules.variables[axes[ax]].universe
        vals = eval_axis(ax, np.repeat(every, len(u)), np.tile(u, n_sl)).reshape(n_sl, len(u), 2)
        points.append([{float(x): vals[s, i] for i, x in enumerate(u)} for s in range(n_sl)])
    # the gain is (M0 + Ma + Mb) / (A0 + Aa + Ab): errors in A and M count divided by the
    # smallest total area of the slice
    floor = const[:, 0] + np.array([sum(min(v[0] for v in points[ax][s].values())
                                        for ax in range(2)) for s in range(n_sl)])
    floor = np.maximum(floor, 1e-12)
    err = 0.0
    for ax in range(2):
        span = hi[ax] - lo[ax]
        pending = []
        for s in range(n_sl):
            xs = sorted(points[ax][s])
            pending += [(s, xs[i], xs[i + 1]) for i in range(len(xs) - 1)]
        while pending:
            ps = np.array([p[0] for p in pending])
            left = np.array([p[1] for p in pending])
            right = np.array([p[2] for p in pending])
            mid = (left + right) / 2
            got = eval_axis(ax, ps, mid)
            vl = np.array([points[ax][s][x] for s, x, _ in pending])
            vr = np.array([points[ax][s][x] for s, _, x in pending])
            e = np.abs(got - (vl + vr) / 2).sum(axis=1) / floor[ps]
            split = (e > TABLE_TOLERANCE) & (right - left > _MIN_WIDTH * span)
            if np.any(~split):
                err = max(err, float(e[~split].max()))
            nxt = []
            for k in np.flatnonzero(split):
                s, x0, x1 = pending[k]
                xm = float(mid[k])
                points[ax][s][xm] = got[k]
                nxt += [(s, x0, xm), (s, xm, x1)]
            pending = nxt
    # Resample the exact piecewise-linear curves on uniform knots: the universe's points
    # (where the membership functions bend, the strongest kinks) with each interval halved
    # until the curves are matched within TABLE_TOLERANCE_UNIFORM at their own knots, where
    # the other kinks are. The hot path then needs no search.
    values = []
    sizes = []
    resample_err = 0.0
    for ax in range(2):
        curves = []
        for s in range(n_sl):
            kx = np.array(sorted(points[ax][s]), dtype=np.float64)
            curves.append((kx, np.array([points[ax][s][x] for x in kx])))
        n = len(rules.variables[axes[ax]].universe)
        while True:
            grid = np.linspace(lo[ax], hi[ax], n)
            tab = np.stack([np.stack([np.interp(grid, kx, v[:, q]) for q in range(2)])
                            for kx, v in curves])  # (S, 2, n)
            worst = 0.0
            for s, (kx, v) in enumerate(curves):
                back = np.stack([np.interp(kx, grid, tab[s, q]) for q in range(2)], axis=1)
                worst = max(worst, float(np.abs(back - v).sum(axis=1).max() / floor[s]))
            if worst <= TABLE_TOLERANCE_UNIFORM or 2 * n - 1 > _UNIFORM_MAX:
                break
            n = 2 * n - 1
        resample_err += worst  # the two axes' errors add up in the gain
        values.append(tab)
        sizes.append(n)
    axis = np.array([[lo[a], hi[a], (sizes[a] - 1) / (hi[a] - lo[a])] for a in range(2)])
    return StageTable(True, values[0], values[1], const, axis, np.zeros((0, 2, 2)),
                      err + resample_err)


def _grid_stage(rules: RuleSet, output: str, axes: tuple[str, str],
                fixed: list[dict[str, float]]) -> StageTable:
    """Return a uniform 2D table of a stage that is not separable (approximate)."""
    n_sl = len(fixed)
    xs = [np.linspace(rules.variables[a].universe[0], rules.variables[a].universe[-1],
                      TENSOR_KNOTS) for a in axes]
    mids = [(x[:-1] + x[1:]) / 2 for x in xs]

    def table(xa: npt.NDArray[np.float64], xb: npt.NDArray[np.float64]
              ) -> npt.NDArray[np.float64]:
        A, B = np.meshgrid(xa, xb, indexing="ij")
        which = np.repeat(np.arange(n_sl), A.size)
        inputs = _inputs(fixed, which, {axes[0]: np.tile(A.ravel(), n_sl),
                                        axes[1]: np.tile(B.ravel(), n_sl)})
        return _stage_eval(rules, output, inputs).reshape(n_sl, len(xa), len(xb))

    grid = table(xs[0], xs[1])
    centre = table(mids[0], mids[1])
    pred = (grid[:, :-1, :-1] + grid[:, 1:, :-1] + grid[:, :-1, 1:] + grid[:, 1:, 1:]) / 4
    err = float(np.abs(centre - pred).max())
    axis = np.array([[x[0], x[-1], (len(x) - 1) / (x[-1] - x[0])] for x in xs])
    return StageTable(False, np.zeros((n_sl, 2, 2)), np.zeros((n_sl, 2, 2)),
                      np.zeros((n_sl, 2)), axis, grid, err)


def compile_gain_table(rules: RuleSet, qualities: Sequence[float]) -> GainTable:
    """Return the gain table of `rules` for the sensor `qualities` (cached in memory).

    Parameters
    ----------
    rules : RuleSet
        Parsed rules.
    qualities : sequence of float, length N_SENSOR_KINDS
        ``qualities[kind]``: configured quality of sensor kind ``kind`` (laser, IR, foot,
        scanner), in [0, 1].

    Returns
    -------
    GainTable
        Deterministic: the same rules and qualities give the same bytes.

    Raises
    ------
    ConfigError
        If no rule gives an output a non-zero membership somewhere on the table.
    """
    qual = tuple(float(q) for q in qualities)
    if len(qual) != N_SENSOR_KINDS:
        raise ValueError(f"qualities: expected {N_SENSOR_KINDS} values (laser, ir, foot, "
                         f"scanner), got {len(qual)}")
    if not all(0.0 <= q <= 1.0 for q in qual):
        raise ValueError(f"qualities: expected values in [0, 1], got {qual}")
    key = (rules.sha256, qual)
    hit = _TABLE_CACHE.get(key)
    if hit is not None:
        return hit
    n_count = int(math.ceil(rules.variables["count"].hi)) + 1
    combos = {
        "k_cred": [{"quality": q, "count": float(c)} for q in qual for c in range(n_count)],
        "k_in": [{"quality": q, "count": float(c), "sensors": float(s)}
                 for q in qual for c in range(n_count) for s in range(_SENSOR_ROWS)]}
    stages = []
    maps = []
    for output, axes in _STAGES:
        reps, index = _slices(rules, output, combos[output])
        region = separable_regions(rules, output, axes)
        if region is not None:
            stages.append(_separable_stage(rules, output, axes, reps, region))
        else:
            stages.append(_grid_stage(rules, output, axes, reps))
        maps.append(np.array(index, dtype=np.int64))
    fbuf, ibuf = _pack(maps[0].reshape(N_SENSOR_KINDS, n_count),
                       maps[1].reshape(N_SENSOR_KINDS, n_count, _SENSOR_ROWS), stages)
    table = GainTable(rules.sha256, qual, fbuf, ibuf,
                      (stages[0].error_estimate, stages[1].error_estimate))
    _TABLE_CACHE[key] = table
    return table


def remember_table(table: GainTable) -> None:
    """Put `table` (e.g. read from a disk cache) into the in-memory cache of compiled tables."""
    _TABLE_CACHE[(table.rules_sha256, table.qualities)] = table


def cached_table(rules: RuleSet, qualities: Sequence[float]) -> GainTable | None:
    """Return the in-memory compiled table for (rules, qualities), or None."""
    return _TABLE_CACHE.get((rules.sha256, tuple(float(q) for q in qualities)))


# ---------------------------------------------------------------- hot path


@numba.njit(cache=True, inline="always")
def _lerp(fbuf: Any, off: int, n: int, lo: float, scale: float, s: int, x: float
          ) -> tuple[float, float]:
    # (area, moment) of slice s at x from a (slices, 2, n) block at `off` on uniform knots.
    # Clamping instead of early returns: those made numba's code several times slower.
    u = (x - lo) * scale
    if u != u:  # NaN
        u = 0.0
    u = min(max(u, 0.0), n - 1.0)
    i = min(int(u), n - 2)
    w = u - i
    v = off + 2 * s * n + i
    a0 = fbuf[v]
    m0 = fbuf[v + n]
    return a0 + w * (fbuf[v + 1] - a0), m0 + w * (fbuf[v + n + 1] - m0)


@numba.njit(cache=True, inline="always")
def _stage(fbuf: Any, ibuf: Any, base: int, s: int, xa: float, xb: float) -> float:
    # One stage's output for slice s at the continuous inputs (xa, xb).
    ax = ibuf[base + 7]
    if ibuf[base] == 1:
        aa, ma = _lerp(fbuf, ibuf[base + 4], ibuf[base + 2], fbuf[ax], fbuf[ax + 2], s, xa)
        ab, mb = _lerp(fbuf, ibuf[base + 5], ibuf[base + 3], fbuf[ax + 3], fbuf[ax + 5], s, xb)
        c = ibuf[base + 6] + 2 * s
        return (fbuf[c + 1] + ma + mb) / (fbuf[c] + aa + ab)
    na = ibuf[base + 9]
    nb = ibuf[base + 10]
    u = (xa - fbuf[ax]) * fbuf[ax + 2]
    v = (xb - fbuf[ax + 3]) * fbuf[ax + 5]
    if u != u:
        u = 0.0
    if v != v:
        v = 0.0
    u = min(max(u, 0.0), na - 1.0)
    v = min(max(v, 0.0), nb - 1.0)
    i = min(int(u), na - 2)
    j = min(int(v), nb - 2)
    wu = u - i
    wv = v - j
    g = ibuf[base + 8] + (s * na + i) * nb + j
    return ((1.0 - wu) * ((1.0 - wv) * fbuf[g] + wv * fbuf[g + 1])
            + wu * ((1.0 - wv) * fbuf[g + nb] + wv * fbuf[g + nb + 1]))


@numba.njit(cache=True)
def k_gains(args: tuple[Any, Any], kind: int, motion: float, neigh: float, count: int,
            age_ms: float, n_sensors: int) -> tuple[float, float]:
    """Return (k_cred, k_in) in [0, 1] for one measurement, read from a compiled table.

    Parameters
    ----------
    args : tuple
        ``GainTable.kernel_args``, passed unchanged.
    kind : int
        Sensor kind of the measurement (``SENSOR_LASER`` ... ``SENSOR_SCANNER``).
    motion : float
        Body speed / maximum speed, in [0, 1]; 0 = at rest. Clamped to its universe.
    neigh : float
        Neighbourhood term of eq. 3, in [0, 1]; 0 = the neighbours agree. Clamped.
    count : int
        Number of prior measurements of the cell (0 for a fresh cell); clamped to the table.
    age_ms : float
        Milliseconds since the cell's last measurement (huge for a never-measured cell);
        clamped to the age universe.
    n_sensors : int
        Number of distinct sensor kinds that contributed before, 0..4 (clamped).
    """
    fbuf, ibuf = args
    if kind < 0 or kind >= ibuf[1]:
        raise ValueError("k_gains: sensor kind out of range")
    n_count = ibuf[2]
    n_srows = ibuf[3]
    c = min(max(count, 0), n_count - 1)
    s = min(max(n_sensors, 0), n_srows - 1)
    s1 = ibuf[ibuf[4] + kind * n_count + c]
    s2 = ibuf[ibuf[5] + (kind * n_count + c) * n_srows + s]
    k_cred = _stage(fbuf, ibuf, ibuf[6], s1, motion, neigh)
    k_in = _stage(fbuf, ibuf, ibuf[7], s2, k_cred, age_ms)
    return k_cred, k_in
