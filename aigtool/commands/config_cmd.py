"""`aigtool config`: print or check a configuration."""

from __future__ import annotations

from pathlib import Path

import click

from aigtool.commands.options import config_option
from aigtool.config import dump_toml, load_config


@click.command("config")
@click.option("--defaults", is_flag=True, help="Print the complete default configuration as "
              "commented TOML.")
@config_option
def command(defaults: bool, config_path: Path | None) -> None:
    """Print the default configuration, or check a config file and print it in full.

    `aigtool config --defaults > aigtool.toml` gives a file to edit; `aigtool config --config
    aigtool.toml` checks it and prints the complete configuration it results in.
    """
    if defaults or config_path is None:
        click.echo(dump_toml(load_config(None)), nl=False)
        return
    click.echo(dump_toml(load_config(config_path)), nl=False)
