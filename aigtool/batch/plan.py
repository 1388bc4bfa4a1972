"""The plan of ``aigtool batch``: PLAN.toml read, checked and expanded into jobs.

A job is one (log, config, rules, model). Its key is the SHA-256 of everything its outputs
depend on: the log's content, the effective configuration, the rules text, the model, the
steps to run, the survey and truth and the metric parameters, and the aigtool version. The
key names its build directory and seeds it; the order of the plan never enters. The format of
the plan is in docs/batch.md. Nothing here needs Dask.
"""

from __future__ import annotations

import glob
import hashlib
import inspect
import itertools
import json
import math
import os
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from aigtool import __version__
from aigtool.batch.variants import (
    DEFAULT_NAME,
    PlanError,
    Variant,
    config_variants,
    relative,
    rules_variants,
)
from aigtool.errors import AigtoolError

STEPS = ("build", "metrics", "compare")
"""What a job can run: ``build`` always, ``metrics`` against the log's survey, ``compare``
against the reference job of the same log (the first config, rules and model)."""

PLAN_KEYS = ("run", "logs", "configs", "rules", "models", "metrics")
LOG_KEYS = ("path", "survey", "truth")
VARIANT_KEYS = {"configs": ("files", "grid"), "rules": ("files", "sweep")}
METRIC_KEYS = {"tolerance_m": 0.02, "corridor_m": 0.35, "align": True}


@dataclass(frozen=True)
class LogEntry:
    """One log of the plan, with what its metrics are measured against."""

    path: str
    label: str
    sha256: str
    survey: str | None = None
    truth: str | None = None
    survey_sha256: str | None = None
    truth_sha256: str | None = None


@dataclass(frozen=True)
class Job:
    """One (log, config, rules, model) and the steps to run on it."""

    key: str
    log: LogEntry
    config: Variant
    rules: Variant
    model: str
    steps: tuple[str, ...]
    metrics: tuple[tuple[str, Any], ...]
    reference: str | None = None
    """Key of the job this one is compared with (``compare``), None when it is that job."""

    @property
    def id(self) -> str:
        """Return the short job id: the first 16 hex digits of the key."""
        return self.key[:16]

    @property
    def seed(self) -> int:
        """Return the job's seed, taken from its key (never from its place in the plan)."""
        return int(self.key[:15], 16)

    def config_file(self, out_dir: Path) -> Path:
        """Return where the batch writes this job's configuration under `out_dir`."""
        return out_dir / "inputs" / f"config-{self.config.sha256[:16]}.toml"

    def rules_file(self, out_dir: Path) -> Path:
        """Return where the batch writes this job's rules under `out_dir`."""
        return out_dir / "inputs" / f"rules-{self.rules.sha256[:16]}.rules"

    def build_dir(self, out_dir: Path) -> Path:
        """Return the job's build directory: ``builds/<id>`` under `out_dir`."""
        return out_dir / "builds" / self.id


@dataclass
class Plan:
    """A plan read from PLAN.toml: its jobs in plan order, duplicates removed."""

    path: Path
    jobs: list[Job]
    steps: tuple[str, ...]
    duplicates: int = 0
    param_keys: list[str] = field(default_factory=list)

    def input_paths(self) -> list[str]:
        """Return every file the workers read: logs, surveys and truths."""
        seen: dict[str, None] = {}
        for job in self.jobs:
            for p in (job.log.path, job.log.survey, job.log.truth):
                if p is not None:
                    seen[p] = None
        return list(seen)


# ---------------------------------------------------------------- reading

def load_plan(path: Path) -> Plan:
    """Return the plan in the TOML file at `path`, expanded into jobs.

    Raises
    ------
    PlanError
        The file cannot be read, or a key, a path or a value is bad; the message names it.
    """
    where = str(path)
    try:
        data = tomllib.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise PlanError(f"{where}: no such plan file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PlanError(f"{where}: cannot read the plan: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise PlanError(f"{where}: invalid TOML: {exc}") from None
    _known(data, PLAN_KEYS, where, "")
    base = path.resolve().parent
    steps = _steps(data.get("run", ["build"]), where)
    metrics = _metric_params(data.get("metrics", {}), where)
    logs = _logs(data.get("logs"), base, where, "metrics" in steps)
    configs = _variants("configs", data.get("configs", [DEFAULT_NAME]), base, where,
                        config_variants)
    rules = _variants("rules", data.get("rules", [DEFAULT_NAME]), base, where, rules_variants)
    models = _models(data.get("models", ["aig"]), where)
    return _expand(path, logs, configs, rules, models, steps, metrics)


def _known(table: Mapping[str, Any], keys: Sequence[str], where: str, prefix: str) -> None:
    for key in table:
        if key not in keys:
            raise PlanError(f"{where}: unknown key '{prefix}{key}' (expected one of "
                            f"{', '.join(keys)})")


def _str_list(value: Any, where: str, key: str) -> list[str]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise PlanError(f"{where}: key '{key}' must be a non-empty list of strings")
    return list(value)


def _steps(value: Any, where: str) -> tuple[str, ...]:
    names = _str_list(value, where, "run")
    for n in names:
        if n not in STEPS:
            raise PlanError(f"{where}: key 'run': unknown step '{n}' (expected some of "
                            f"{', '.join(STEPS)})")
    return tuple(s for s in STEPS if s in names or s == "build")


def _metric_params(value: Any, where: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise PlanError(f"{where}: key 'metrics' must be a table")
    _known(value, tuple(METRIC_KEYS), where, "metrics.")
    out = dict(METRIC_KEYS)
    for key, v in value.items():
        if key == "align":
            if not isinstance(v, bool):
                raise PlanError(f"{where}: key 'metrics.align' must be true or false")
        elif (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
              or v < 0):
            raise PlanError(f"{where}: key 'metrics.{key}' must be a number >= 0, got {v!r}")
        out[key] = float(v) if key != "align" else v
    return out


def _matches(pattern: str, base: Path, key: str, where: str) -> list[Path]:
    full = pattern if os.path.isabs(pattern) else str(base / pattern)
    if glob.has_magic(pattern):
        found = sorted(Path(p) for p in glob.glob(full, recursive=True))
        if not found:
            raise PlanError(f"{where}: key '{key}': '{pattern}' matches nothing")
        return found
    p = Path(full)
    if not p.exists():
        raise PlanError(f"{where}: key '{key}': {p}: no such file")
    return [p]


def _per_log(template: Any, log: Path, base: Path, key: str, where: str) -> str | None:
    if template is None:
        return None
    if not isinstance(template, str):
        raise PlanError(f"{where}: key '{key}' must be a path")
    stem = log.name.split(".")[0] if log.is_file() else log.name
    try:
        text = template.format(dir=str(log.parent), stem=stem, name=log.name)
    except (KeyError, IndexError, ValueError) as exc:
        raise PlanError(f"{where}: key '{key}': bad placeholder in '{template}' ({exc}; "
                        f"expected {{dir}}, {{stem}} or {{name}})") from None
    p = Path(text) if os.path.isabs(text) else base / text
    if not p.is_file():
        raise PlanError(f"{where}: key '{key}': {p}: no such file (for log {log})")
    return str(p.resolve())


def _digest(path: str) -> str:
    from aigtool.report.provenance import sha256_file

    return sha256_file(path)


def _logs(value: Any, base: Path, where: str, need_survey: bool) -> list[LogEntry]:
    if value is None:
        raise PlanError(f"{where}: key 'logs' is missing: name the logs by paths or globs")
    entries = value if isinstance(value, list) else [value]
    if not entries:
        raise PlanError(f"{where}: key 'logs' is empty")
    out: dict[str, LogEntry] = {}
    for i, entry in enumerate(entries):
        key = f"logs[{i}]"
        if isinstance(entry, str):
            entry = {"path": entry}
        if not isinstance(entry, dict):
            raise PlanError(f"{where}: key '{key}' must be a path, a glob or a table")
        _known(entry, LOG_KEYS, where, f"{key}.")
        if not isinstance(entry.get("path"), str):
            raise PlanError(f"{where}: key '{key}.path' is missing (a path or a glob)")
        for log in _matches(entry["path"], base, f"{key}.path", where):
            survey = _per_log(entry.get("survey"), log, base, f"{key}.survey", where)
            truth = _per_log(entry.get("truth"), log, base, f"{key}.truth", where)
            if need_survey and survey is None:
                raise PlanError(f"{where}: key '{key}.survey' is missing: run = metrics needs "
                                f"a survey for {log}")
            resolved = str(log.resolve())
            try:
                sha = _digest(resolved)
            except AigtoolError as exc:
                raise PlanError(f"{where}: key '{key}.path': {exc}") from None
            out.setdefault(resolved, LogEntry(
                resolved, relative(log, base), sha, survey, truth,
                None if survey is None else _digest(survey),
                None if truth is None else _digest(truth)))
    return list(out.values())


def _grid_points(table: Any, where: str, key: str) -> list[tuple[tuple[str, Any], ...]]:
    if not isinstance(table, dict) or not table:
        raise PlanError(f"{where}: key '{key}' must be a table of key = [values]")
    axes = []
    for name, values in table.items():
        if not isinstance(values, list) or not values:
            raise PlanError(f"{where}: key '{key}.\"{name}\"' must be a non-empty list of values")
        axes.append([(name, v) for v in values])
    return [tuple(point) for point in itertools.product(*axes)]


def _variants(section: str, value: Any, base: Path, where: str, make: Any) -> list[Variant]:
    if isinstance(value, (str, list)):
        files, points = _str_list(value, where, section), [()]
    elif isinstance(value, dict):
        _known(value, VARIANT_KEYS[section], where, f"{section}.")
        files = _str_list(value.get("files", [DEFAULT_NAME]), where, f"{section}.files")
        grid_key = VARIANT_KEYS[section][1]
        points = ([()] if grid_key not in value
                  else _grid_points(value[grid_key], where, f"{section}.{grid_key}"))
    else:
        raise PlanError(f"{where}: key '{section}' must be a list of files or a table")
    out: dict[str, Variant] = {}
    for name in files:
        for v in make(name, points, base, where):
            out.setdefault(v.sha256, v)
    return list(out.values())


# ---------------------------------------------------------------- models and jobs

def build_takes_model() -> bool:
    """Return whether :func:`aigtool.build.run_build` takes a ``model`` (map models)."""
    from aigtool.build import run_build

    return "model" in inspect.signature(run_build).parameters


def _models(value: Any, where: str) -> list[str]:
    names = list(dict.fromkeys(_str_list(value, where, "models")))
    if not build_takes_model():
        other = [n for n in names if n != "aig"]
        if other:
            raise PlanError(f"{where}: key 'models': unknown model '{other[0]}' (this aigtool "
                            f"builds the aig model only)")
        return names
    import importlib

    known = getattr(importlib.import_module("aigtool.grid.models"), "MODEL_NAMES", None)
    for n in names:
        if known is not None and n not in known:
            raise PlanError(f"{where}: key 'models': unknown model '{n}' (expected one of "
                            f"{', '.join(known)})")
    return names


def job_key(log: LogEntry, config: Variant, rules: Variant, model: str,
            steps: Sequence[str], metrics: Mapping[str, Any]) -> str:
    """Return the content hash of a job's inputs (hex SHA-256)."""
    doc = {"aigtool": __version__, "log": log.sha256, "config": config.sha256,
           "rules": rules.sha256, "model": model, "steps": list(steps),
           "survey": log.survey_sha256, "truth": log.truth_sha256,
           "metrics": dict(metrics) if "metrics" in steps else None}
    blob = json.dumps(doc, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


def _expand(path: Path, logs: list[LogEntry], configs: list[Variant], rules: list[Variant],
            models: list[str], steps: tuple[str, ...], metrics: dict[str, Any]) -> Plan:
    jobs: list[Job] = []
    seen: set[str] = set()
    duplicates = 0
    mparams = tuple(sorted(metrics.items()))
    for log in logs:
        ref = job_key(log, configs[0], rules[0], models[0], steps, metrics)
        for config, rule, model in itertools.product(configs, rules, models):
            key = job_key(log, config, rule, model, steps, metrics)
            if key in seen:
                duplicates += 1
                continue
            seen.add(key)
            reference = None if key == ref or "compare" not in steps else ref
            jobs.append(Job(key, log, config, rule, model, steps, mparams, reference))
    params: dict[str, None] = {}
    for v in configs:
        params.update({f"config.{k}": None for k, _ in v.params})
    for v in rules:
        params.update({f"rules.{k}": None for k, _ in v.params})
    return Plan(path, jobs, steps, duplicates, list(params))
