"""Footholds (paper III-C, Alg. 2): step events, foot environment maps, eq. 4-6.

A pure layer: numpy only, no file or terminal I/O. :class:`DecisionRecorder` is the
``on_liftoff`` callback of :class:`aigtool.pipeline.Pipeline`: at every lift-off it builds the
foot map L around P_v from the map as it stands at that moment and records the decision. It
reads only the attributes ``base_map``, ``global_map`` and ``model`` (the robot's nominal feet)
of the pipeline and ``t_ns``, ``leg``,
``foot_world_m`` and ``body_pose`` of the event, so this package does not import the pipeline
(the layers run downward only).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool.config import LEG_NAMES, FootholdConfig
from aigtool.footholds.decide import (
    K_L_CHOICES,
    Choice,
    Decision,
    choose,
    decide,
    distance_weights,
    map_credibility,
)
from aigtool.footholds.fast import decide_at
from aigtool.footholds.footmap import FootMap, cell_centres_xy_m, foot_map, foot_map_cells
from aigtool.footholds.steps import StepPlanner, Steps, detect_steps, nominal_position

__all__ = ["K_L_CHOICES", "Choice", "Decision", "DecisionRecorder", "FootMap", "StepPlanner",
           "Steps", "cell_centres_xy_m", "choose", "decide", "detect_steps", "distance_weights",
           "foot_map", "foot_map_cells", "map_credibility", "nominal_position",
           "workspace_centre"]


class DecisionRecorder:
    """The footholds stage as a pipeline ``on_liftoff`` callback: one decision per lift-off.

    Parameters
    ----------
    cfg : FootholdConfig
        Foot map size and cells, reach range, ``cred_min`` and ``k_l`` (config ``[footholds]``).
    step_body_xy_m : (float, float), optional
        A fixed step vector in the body's heading frame (``--step``), instead of the gait rule
        (:class:`~aigtool.footholds.steps.StepPlanner`).

    Attributes
    ----------
    decisions : list of Decision
        In lift-off order.
    """

    def __init__(self, cfg: FootholdConfig, *,
                 step_body_xy_m: npt.ArrayLike | None = None) -> None:
        if cfg.k_l not in K_L_CHOICES:
            raise ValueError(f"footholds.k_l must be one of {', '.join(K_L_CHOICES)}, got "
                             f"{cfg.k_l!r}")
        foot_map_cells(cfg.map_size_m, cfg.cell_m)  # validate before the first lift-off
        self.cfg = cfg
        self.planner = StepPlanner(step_body_xy_m)
        self.decisions: list[Decision] = []

    def __call__(self, pipeline: Any, event: Any) -> None:
        """Record the decision for lift-off `event` with the pipeline's maps as they stand."""
        c = self.cfg
        step = self.planner.step(event.leg, event.body_pose)
        p_v = nominal_position(event.foot_world_m, step)
        ws = workspace_centre(getattr(pipeline, "model", None), event.leg, event.body_pose,
                              step, c.workspace_ahead)
        # foot_map and decide in one compiled call, the same decision bit for bit
        self.decisions.append(decide_at(
            pipeline.base_map, pipeline.global_map, p_v, map_size_m=c.map_size_m,
            cell_m=c.cell_m, reach_up_m=c.reach_up_m, reach_down_m=c.reach_down_m,
            cred_min=c.cred_min, k_l=c.k_l, index=len(self.decisions), t_ns=event.t_ns,
            leg=event.leg, step_xy_m=step, workspace_xy_m=ws, workspace_m=c.workspace_m))


def workspace_centre(model: Any, leg: str, body_pose: npt.ArrayLike, step_xy_m: npt.ArrayLike,
                     ahead: float) -> np.ndarray | None:
    """Return the centre (x, y) of the leg's workspace at lift-off; None without a robot model.

    The leg's nominal foot position (``model.nominal_feet_m``, base_link) carried into the world
    by the body pose at lift-off, plus `ahead` times the step vector: where the walking
    controller sets the foot down when nothing is decided (docs/footholds.md, "Workspace").
    """
    feet = getattr(model, "nominal_feet_m", None)
    if feet is None or leg not in LEG_NAMES:
        return None
    pose = np.asarray(body_pose, dtype=np.float64)
    foot = pose[:3, :3] @ np.asarray(feet[LEG_NAMES.index(leg)], dtype=np.float64) + pose[:3, 3]
    return foot[:2] + ahead * np.asarray(step_xy_m, dtype=np.float64)[:2]
