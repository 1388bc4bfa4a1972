"""Option bundles shared by the commands, and the helpers that turn their values into objects."""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import click

from aigtool.config import Config, load_config

F = TypeVar("F", bound=Callable[..., Any])


def protects(*names: str) -> Callable[[F], F]:
    """Make the command's path parameters `names` inputs that no output may replace.

    Place it directly under ``@click.command``. See
    :func:`aigtool.report.files.protected_inputs`.
    """
    def wrap(fn: F) -> F:
        @functools.wraps(fn)
        def run(*args: Any, **kwargs: Any) -> Any:
            from aigtool.report.files import protected_inputs

            with protected_inputs(*(kwargs.get(n) for n in names)):
                return fn(*args, **kwargs)
        return run  # type: ignore[return-value]
    return wrap


def config_option(fn: F) -> F:
    """Add `--config FILE` (TOML; see `aigtool config --defaults`)."""
    return click.option("--config", "config_path", type=click.Path(dir_okay=False, path_type=Path),
                        default=None, help="TOML configuration file (see `aigtool config "
                        "--defaults`).")(fn)


def rules_option(fn: F) -> F:
    """Add `--rules FILE` (fuzzy rules replacing the shipped ones)."""
    return click.option("--rules", "rules_path", type=click.Path(dir_okay=False, path_type=Path),
                        default=None, help="Fuzzy rules file replacing the shipped rules.")(fn)


def force_option(fn: F) -> F:
    """Add `--force` (overwrite existing outputs)."""
    return click.option("--force", is_flag=True, help="Overwrite existing outputs.")(fn)


def quiet_option(fn: F | None = None, *, also: str = "summary table") -> Any:
    """Add `--quiet` (no progress display, nor the `also` it names; aigtool/commands/progress.py).

    Used bare (``@quiet_option``) or with what else it silences (``@quiet_option(also=...)``).
    """
    def add(f: F) -> F:
        return click.option("--quiet", "-q", is_flag=True,
                            help=f"No progress bar or stage lines, no {also}.")(f)
    return add if fn is None else add(fn)


def verbose_option(fn: F) -> F:
    """Add `-v` / `--verbose` (the time of each stage on stderr; aigtool/commands/progress.py)."""
    return click.option("-v", "--verbose", is_flag=True,
                        help="Print the time of each stage, and the total, on stderr.")(fn)


def resolve_config(config_path: Path | None, rules_path: Path | None = None) -> Config:
    """Return the configuration from `--config`, with `--rules` taking precedence over its key."""
    cfg = load_config(config_path)
    if rules_path is not None:
        cfg.rules = str(rules_path)
    return cfg
