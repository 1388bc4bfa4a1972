"""Maps and foothold decisions measured against surveyed terrain (`aigtool metrics`).

Everything is compared on the map's own grid: the build's combined 2D map (global map overlaid
with the base map's window, exactly the raster ``aigtool build`` draws) and the survey
rasterised into the same cells (:func:`aigtool.report.survey.rasterise_survey`, the median
height of the survey points in each cell). The definitions are in ``docs/metrics.md``:

- **compared cells**: classified cells of the map (elevation defined, ``cred >= cred_min``)
  whose survey height is defined. Elevation error = map - survey (metres, signed);
  ``elevation_mae_m``, ``elevation_rmse_m`` and ``elevation_p95_m`` (95th percentile of the
  absolute error) are taken over them.
- **coverage**: of the surveyed cells whose centre lies within ``corridor_m`` (0.35 m) of the
  robot's path, the share that is classified in the map.
- **unclassified_fraction**: of the map's defined cells, the share with ``cred < cred_min``
  (the white cells of the paper's Fig. 4; the build summary counts the same cells).
- **false_obstacle_rate**: of the compared cells, the share more than ``obstacle_m`` (3 cm)
  above the survey: ground the map shows as an obstacle that is not there.
- **error vs credibility**: |error| in credibility bins over every defined and surveyed cell
  (unclassified ones included, since that is where low credibility lives), and Spearman's rank
  correlation between credibility and |error| over the same cells.
- **footholds** (from ``decisions.csv``): each chosen foothold is judged by the surveyed
  ground where the foot comes down against the height it expects there, ``dz = survey -
  expected``: ``expected`` when ``|dz| <= tolerance_m``, ``collision`` when the terrain is
  higher (``dz > tolerance_m``: the foot strikes it before it expects to), ``early`` (early
  positive) when it is lower (``dz < -tolerance_m``: the foot expects the ground too early).
  With a truth that lists the feet (``truth.csv`` touch-downs) and decisions that carry P_a
  (``lift_*``), the judgement is in the *foot frame* (:class:`FootFrame`): the foot moves from
  where it truly stands by the step the robot planned, ``chosen - lift``, and expects the
  ground ``chosen_z - lift_z`` above its own height. Otherwise it is in the *map frame*: the
  survey height in the chosen cell against ``chosen_z``; the foot-frame report gives the
  map-frame figures too (``map_frame``). Fractions are of the judged decisions; decisions
  without a foothold ("none") and footholds without survey data are counted separately.
  Upward, downward and level steps are told apart by the survey height there against the
  lifting foot's height, with the edge threshold.
- **edges**: a height jump of more than ``edge_m`` (3 cm) between two side-neighbouring survey
  cells; the edge lies on their shared side. The distance of a foothold to the nearest edge is
  measured from its x, y to the nearest edge midpoint.

The package is split along the run: :mod:`~aigtool.report.metrics.inputs` (the build's map, the
decisions, the truth), :mod:`~aigtool.report.metrics.geometry` (corridor, edges, sampling),
:mod:`~aigtool.report.metrics.maps` and :mod:`~aigtool.report.metrics.footholds` (the metrics),
:mod:`~aigtool.report.metrics.run` (:func:`compute_metrics`),
:mod:`~aigtool.report.metrics.output` (JSON, table, PNG), and
:mod:`~aigtool.report.metrics.sections` (the typed sections of the report). A new metric is a
field of a section and a line in the function that computes it; docs/metrics.md defines it.
"""

from __future__ import annotations

from aigtool.errors import MetricsError
from aigtool.report.metrics.footholds import classify_footholds, foothold_metrics
from aigtool.report.metrics.geometry import (
    corridor_mask,
    distance_to_edges,
    edge_points,
    sample_raster,
)
from aigtool.report.metrics.inputs import (
    DECISION_COLUMNS,
    BuildMap,
    Decisions,
    FootFrame,
    MapGrid,
    StartPose,
    TruthFeet,
    foot_frame,
    load_build_map,
    path_from_decisions,
    read_decisions,
    read_truth,
    read_truth_feet,
    read_truth_path,
)
from aigtool.report.metrics.maps import map_metrics
from aigtool.report.metrics.output import format_table, to_json, write_metrics_png
from aigtool.report.metrics.run import MetricsResult, compute_metrics
from aigtool.report.metrics.sections import (
    DEFAULT_CORRIDOR_M,
    DEFAULT_EDGE_M,
    DEFAULT_OBSTACLE_M,
    DEFAULT_TOLERANCE_M,
    OUTCOMES,
    FootholdReport,
    MapReport,
    MetricsReport,
)

__all__ = [
    "DECISION_COLUMNS", "DEFAULT_CORRIDOR_M", "DEFAULT_EDGE_M", "DEFAULT_OBSTACLE_M",
    "DEFAULT_TOLERANCE_M", "OUTCOMES", "BuildMap", "Decisions", "FootFrame", "FootholdReport",
    "MapGrid", "MapReport", "MetricsError", "MetricsReport", "MetricsResult", "StartPose",
    "TruthFeet", "classify_footholds", "compute_metrics", "corridor_mask", "distance_to_edges",
    "edge_points", "foot_frame", "foothold_metrics", "format_table", "load_build_map",
    "map_metrics", "path_from_decisions", "read_decisions", "read_truth", "read_truth_feet",
    "read_truth_path", "sample_raster", "to_json", "write_metrics_png",
]
