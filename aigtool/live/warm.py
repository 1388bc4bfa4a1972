"""The live session's warm-up: the compiled kernels ready before the port opens."""

from __future__ import annotations

from aigtool.config import Config
from aigtool.footholds import DecisionRecorder
from aigtool.grid.fuzzy import RuleSet
from aigtool.pipeline import Pipeline

__all__ = ["warm_up"]


def warm_up(rules: RuleSet) -> None:
    """Run the pipeline and the footholds stage once on a few simulated seconds.

    The compiled kernels are compiled (or loaded from their cache) on first use, which takes
    about a second: done here, before the port opens, instead of while the first frames wait.
    The kernels do not depend on the configuration, so the default robot walks here.
    """
    from aigtool.ingest.serial import decode_bytes
    from aigtool.sim.simulate import settings_from_config, simulate

    cfg = Config()
    sim = simulate(settings_from_config(cfg, "parcours", duration_s=4.0), cfg)
    records, _ = decode_bytes(sim.serial_bytes)
    recorder = DecisionRecorder(cfg.footholds)
    pipe = Pipeline(cfg, rules, pose_source="legs", on_liftoff=recorder)
    for start in range(0, len(records), 7):
        pipe.feed(records[start:start + 7])
