"""Fuzzy gains k_cred and k_in of the advanced inference grid (paper III-A, Fig. 1 and Fig. 2).

Two Mamdani stages, as in the paper's Fig. 1:

* stage 1: ``k_cred`` from (quality, motion, neighbourhood, count);
* stage 2: ``k_in`` from (k_cred, quality, count, age, sensors).

One room per step from a rules file to the grid's hot path:

================ =============================================================================
:mod:`.syntax`   the rules file (``docs/fuzzy-rules.md``): :func:`parse_rules` -> :class:`RuleSet`
:mod:`.mamdani`  the Mamdani system vectorised in numpy (:func:`evaluate`) and scikit-fuzzy's
                 ``skfuzzy.control`` as the reference (:func:`direct_gains`, slow)
:mod:`.table`    :class:`GainTable`: the two flat buffers, their named header layout, the bytes
:mod:`.compiler` :func:`compile_gain_table`: the stages tabulated (exact 1D curves for a
                 separable stage, else a bilinear 2D grid), cached in memory
:mod:`.kernel`   :func:`k_gains`, the numba function the grid's update calls per cell
================ =============================================================================

This package re-exports the public names of its modules. It does no file or terminal I/O;
:mod:`aigtool.rules` loads rules files.

Examples
--------
>>> from aigtool.rules import load_rules
>>> table = compile_gain_table(load_rules(None), [0.8, 0.5, 0.95, 0.7])
>>> k_cred, k_in = k_gains(table.kernel_args, SENSOR_LASER, 0.0, 0.1, 3, 200.0, 1)
>>> 0.0 <= k_cred <= 1.0 and 0.0 <= k_in <= 1.0
True
"""

from __future__ import annotations

from aigtool.grid.cells import (
    N_SENSOR_KINDS,
    SENSOR_FOOT,
    SENSOR_IR,
    SENSOR_LASER,
    SENSOR_SCANNER,
)
from aigtool.grid.fuzzy.compiler import (
    TABLE_TOLERANCE,
    TABLE_TOLERANCE_UNIFORM,
    TENSOR_KNOTS,
    cached_table,
    compile_gain_table,
    forget_tables,
    remember_table,
    separable_regions,
)
from aigtool.grid.fuzzy.kernel import gains_prep, k_gains, k_gains_batch
from aigtool.grid.fuzzy.mamdani import direct_gains, evaluate
from aigtool.grid.fuzzy.syntax import (
    INPUTS,
    MF_PARAMS,
    OUTPUTS,
    STAGE1_INPUTS,
    STAGE2_INPUTS,
    Cond,
    Rule,
    RuleSet,
    Term,
    Variable,
    cond_vars,
    membership,
    parse_rules,
)
from aigtool.grid.fuzzy.table import TABLE_FORMAT, GainTable, StageTable

__all__ = [
    "INPUTS", "MF_PARAMS", "N_SENSOR_KINDS", "OUTPUTS", "SENSOR_FOOT", "SENSOR_IR",
    "SENSOR_LASER", "SENSOR_SCANNER", "STAGE1_INPUTS", "STAGE2_INPUTS", "TABLE_FORMAT",
    "TABLE_TOLERANCE", "TABLE_TOLERANCE_UNIFORM", "TENSOR_KNOTS", "Cond", "GainTable", "Rule",
    "RuleSet", "StageTable", "Term", "Variable", "cached_table", "compile_gain_table",
    "cond_vars", "direct_gains", "evaluate", "forget_tables", "gains_prep", "k_gains",
    "k_gains_batch", "membership",
    "parse_rules", "remember_table", "separable_regions",
]
