"""The configurations and rules files of a plan: files, a grid of config keys, a rules sweep.

Each variant is the full text a job reads (the effective config as TOML, the rules text),
checked before any job exists: a config by :func:`aigtool.config.load_config`, a rules text by
:func:`aigtool.rules.load_rules`.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import os
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aigtool.config import Config, dump_toml, load_config
from aigtool.errors import AigtoolError
from aigtool.rules import DEFAULT_RULES_PATH, load_rules

DEFAULT_NAME = "default"


class PlanError(AigtoolError):
    """The plan is bad (a key, a path, a value): one line naming it; exit status 2."""

    exit_code = 2


@dataclass(frozen=True)
class Variant:
    """One configuration or one rules file of the plan, after its grid or sweep point."""

    label: str
    """How the results table names it: the file (relative to the plan) or ``default``, then
    the grid or sweep assignments."""
    text: str
    """The full content: the effective config as TOML, or the rules text."""
    params: tuple[tuple[str, Any], ...] = ()
    """The grid or sweep assignments (dotted key, value), in the plan's order."""

    @property
    def sha256(self) -> str:
        """Return the hex SHA-256 of :attr:`text`."""
        return hashlib.sha256(self.text.encode("utf-8")).hexdigest()


def relative(path: Path, base: Path) -> str:
    """Return `path` relative to `base` in POSIX form (absolute when on another drive)."""
    try:
        return Path(os.path.relpath(path, base)).as_posix()
    except ValueError:
        return str(path)


def _label(name: str, point: Sequence[tuple[str, Any]]) -> str:
    return " ".join([name, *(f"{k}={json.dumps(v)}" for k, v in point)])


# ---------------------------------------------------------------- configs

def _set_config(cfg: Config, dotted: str, value: Any) -> None:
    obj: Any = cfg
    parts = dotted.split(".")
    for part in parts[:-1]:
        nxt = obj.get(part) if isinstance(obj, dict) else getattr(obj, part, None)
        if nxt is None or not (dataclasses.is_dataclass(nxt) or isinstance(nxt, dict)):
            raise KeyError(dotted)
        obj = nxt
    last = parts[-1]
    if (isinstance(obj, dict) and last not in obj) or (
            not isinstance(obj, dict) and (last not in {f.name for f in dataclasses.fields(obj)}
                                           or dataclasses.is_dataclass(getattr(obj, last)))):
        raise KeyError(dotted)
    if isinstance(obj, dict):
        obj[last] = value
    else:
        setattr(obj, last, value)


def _checked_config(text: str) -> Config:
    with tempfile.TemporaryDirectory(prefix="aigtool-plan-") as tmp:
        p = Path(tmp) / "config.toml"
        p.write_text(text, encoding="utf-8")
        try:
            return load_config(p)
        except AigtoolError as exc:
            raise ValueError(str(exc).replace(f"{p}: ", "")) from None


def config_variants(name: str, points: list[tuple[tuple[str, Any], ...]], base: Path,
                     where: str) -> Iterator[Variant]:
    if name == DEFAULT_NAME:
        cfg, label = Config(), DEFAULT_NAME
    else:
        p = Path(name) if os.path.isabs(name) else base / name
        try:
            cfg = load_config(p)
        except AigtoolError as exc:
            raise PlanError(f"{where}: key 'configs': {exc}") from None
        label = relative(p, base)
        if cfg.rules:
            raise PlanError(f"{where}: key 'configs': {p} sets rules = '{cfg.rules}'; name the "
                            f"rules in the plan's key 'rules' instead")
    for point in points:
        c = copy.deepcopy(cfg)
        for key, value in point:
            try:
                _set_config(c, key, value)
            except KeyError:
                raise PlanError(f"{where}: key 'configs.grid.\"{key}\"': no such config key "
                                f"(see `aigtool config --defaults`)") from None
        text = dump_toml(c)
        try:
            _checked_config(text)
        except ValueError as exc:
            raise PlanError(f"{where}: key 'configs.grid' at {_label(label, point)}: "
                            f"{exc}") from None
        yield Variant(_label(label, point), text, tuple(point))


# ---------------------------------------------------------------- rules

def _format_number(v: float | int) -> str:
    return str(int(v)) if float(v).is_integer() else repr(float(v))


def sweep_rules(text: str, point: Sequence[tuple[str, Any]]) -> str:
    """Return the rules `text` with the membership parameters of `point` replaced.

    Each key is ``VARIABLE.TERM`` with a list of all the term's parameters, or
    ``VARIABLE.TERM.N`` with one number for its N-th parameter (from 0).

    Raises
    ------
    KeyError
        A key names no term of the rules, or a parameter the term does not have.
    ValueError
        A value is not a number or a list of numbers.
    """
    lines = text.splitlines(keepends=True)
    terms: dict[str, int] = {}
    var = None
    for i, line in enumerate(lines):
        tokens = line.split("#", 1)[0].split()
        if tokens and tokens[0] in ("INPUT", "OUTPUT") and len(tokens) > 1:
            var = tokens[1]
        elif tokens and tokens[0] == "TERM" and len(tokens) > 3 and var is not None:
            terms[f"{var}.{tokens[1]}"] = i
    for key, value in point:
        term, index = key, None
        if key not in terms and "." in key:
            term, _, last = key.rpartition(".")
            if not last.isdigit():
                raise KeyError(key)
            index = int(last)
        if term not in terms:
            raise KeyError(key)
        i = terms[term]
        tokens = lines[i].split("#", 1)[0].split()
        params = tokens[3:]
        if index is None:
            if not isinstance(value, list) or not value:
                raise ValueError(f"'{key}' takes a list of the term's parameters")
            new = list(value)
        else:
            if index >= len(params):
                raise KeyError(key)
            new = [*params[:index], value, *params[index + 1:]]
        for v in new:
            if isinstance(v, bool) or not isinstance(v, (int, float, str)):
                raise ValueError(f"'{key}': {v!r} is not a number")
        words = [v if isinstance(v, str) else _format_number(v) for v in new]
        lines[i] = " ".join([*tokens[:3], *words]) + "\n"
    return "".join(lines)


def _checked_rules(text: str, label: str) -> None:
    with tempfile.TemporaryDirectory(prefix="aigtool-plan-") as tmp:
        p = Path(tmp) / "plan.rules"
        p.write_text(text, encoding="utf-8")
        try:
            load_rules(p)
        except AigtoolError as exc:
            raise ValueError(str(exc).replace(str(p), label)) from None


def rules_variants(name: str, points: list[tuple[tuple[str, Any], ...]], base: Path,
                    where: str) -> Iterator[Variant]:
    p = DEFAULT_RULES_PATH if name == DEFAULT_NAME else (
        Path(name) if os.path.isabs(name) else base / name)
    label = DEFAULT_NAME if name == DEFAULT_NAME else relative(p, base)
    try:
        text = p.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise PlanError(f"{where}: key 'rules': {p}: cannot read: {exc}") from None
    for point in points:
        try:
            swept = sweep_rules(text, point)
        except KeyError as exc:
            raise PlanError(f"{where}: key 'rules.sweep.\"{exc.args[0]}\"': no such term or "
                            f"parameter in {label}") from None
        except ValueError as exc:
            raise PlanError(f"{where}: key 'rules.sweep': {exc}") from None
        try:
            _checked_rules(swept, label)
        except ValueError as exc:
            raise PlanError(f"{where}: key 'rules.sweep' at {_label(label, point)}: "
                            f"{exc}") from None
        yield Variant(_label(label, point), swept, tuple(point))
