"""The sections of a metrics report, typed, and the default thresholds.

A report is a JSON-able dict (:func:`aigtool.report.metrics.to_json` writes it with sorted keys);
these ``TypedDict`` classes name its sections and their fields, so that a reader and a type
checker know what each holds. Lengths are metres, fractions are in [0, 1], and a value is None
where no cell or decision qualifies.
"""

from __future__ import annotations

from typing import NotRequired, TypedDict

__all__ = ["DEFAULT_CORRIDOR_M", "DEFAULT_EDGE_M", "DEFAULT_OBSTACLE_M", "DEFAULT_TOLERANCE_M",
           "OUTCOMES", "Alignment", "BuildSection", "CellCounts", "CredibilityBin", "EdgeDistance",
           "FootholdReport", "MapFrameFigures", "MapReport", "MetricsReport", "NoFootholds",
           "OutcomeGroup",
           "ParametersSection", "SurveySection", "UpStepFigures"]

DEFAULT_TOLERANCE_M = 0.02
"""A foothold within this height of the surveyed ground is "as expected"."""
DEFAULT_CORRIDOR_M = 0.35
"""Half-width of the walked corridor over which coverage is taken."""
DEFAULT_OBSTACLE_M = 0.03
"""A compared cell this much above the survey is a false obstacle."""
DEFAULT_EDGE_M = 0.03
"""A height jump of more than this between side-neighbouring survey cells is an edge."""

OUTCOMES = ("expected", "collision", "early", "none", "unsurveyed")
"""The outcomes of a foothold decision (:func:`aigtool.report.metrics.classify_footholds`)."""


# ---------------------------------------------------------------- map metrics

class CredibilityBin(TypedDict):
    """|error| of the defined and surveyed cells in one credibility bin [cred_lo, cred_hi)."""

    cred_lo: float
    cred_hi: float
    cells: int
    mae_m: float
    p95_m: float
    classified: bool


class CellCounts(TypedDict):
    """How many cells each metric was taken over."""

    defined: int
    classified: int
    surveyed: int
    compared: int
    false_obstacle: int
    corridor: int


class MapReport(TypedDict):
    """The map metrics (:func:`aigtool.report.metrics.map_metrics`)."""

    elevation_mae_m: float | None
    elevation_rmse_m: float | None
    elevation_p95_m: float | None
    elevation_bias_m: float | None
    elevation_max_abs_m: float | None
    unclassified_fraction: float | None
    false_obstacle_rate: float | None
    coverage: float | None
    credibility_bins: list[CredibilityBin]
    spearman_rho: float | None
    spearman_p: float | None
    cells: CellCounts


# ---------------------------------------------------------------- foothold metrics

class EdgeDistance(TypedDict):
    """Distances of the chosen and nominal footholds to the nearest survey edge."""

    chosen_median_m: float | None
    nominal_median_m: float | None
    chosen_within_cell: float | None
    nominal_within_cell: float | None


class OutcomeGroup(TypedDict):
    """The outcomes of one group of decisions (all, one leg, one kind of step).

    ``expected``, ``collision`` and ``early`` are fractions of the judged decisions, their
    ``*_n`` the counts; ``none`` counts decisions without a foothold, ``unsurveyed`` footholds
    without survey data.
    """

    count: int
    judged: int
    expected: float | None
    expected_n: int
    collision: float | None
    collision_n: int
    early: float | None
    early_n: int
    none: int
    unsurveyed: int
    scan_request_share: float | None
    edge_distance: EdgeDistance
    mean_dz_m: float | None


class UpStepFigures(TypedDict):
    """The up steps of :class:`MapFrameFigures`."""

    count: int
    expected: float | None
    collision: float | None
    early: float | None


class MapFrameFigures(TypedDict):
    """Foot-frame decisions judged at their map coordinates instead, for comparison."""

    judged: int
    expected: float | None
    collision: float | None
    early: float | None
    expected_n: int
    collision_n: int
    early_n: int
    mean_dz_m: float | None
    up: UpStepFigures


class FootholdReport(OutcomeGroup):
    """The foothold metrics (:func:`aigtool.report.metrics.foothold_metrics`).

    ``frame`` is "map" or "foot" (where the decisions were judged); ``per_leg`` holds the legs
    that have decisions, ``steps`` the groups "up", "down" and "level".
    """

    frame: str
    tolerance_m: float
    edge_m: float
    edges: int
    per_leg: dict[str, OutcomeGroup]
    steps: dict[str, OutcomeGroup]
    map_frame: NotRequired[MapFrameFigures]


class NoFootholds(TypedDict):
    """The footholds section of a build without decisions."""

    count: int
    judged: int
    expected: None
    collision: None
    early: None
    none: int
    unsurveyed: int
    tolerance_m: float


# ---------------------------------------------------------------- the whole report

class SurveySection(TypedDict):
    """The survey measured against."""

    path: str
    kind: str
    units: str
    points: int
    points_read: int


class BuildSection(TypedDict):
    """The build measured."""

    path: str
    cred_min: float
    resolution_m: float
    box_cells: list[int]
    decisions: str | None


class ParametersSection(TypedDict):
    """The thresholds, where the robot path came from, and the frame of the comparison."""

    tolerance_m: float
    corridor_m: float
    obstacle_m: float
    edge_m: float
    path: str | None
    frame: str
    pose_source: str | None
    align: str
    alignment: Alignment | None


class Alignment(TypedDict):
    """The rigid transform that moved the truth and the survey into the map's frame."""

    mode: str
    yaw_rad: float
    translation_m: list[float]
    rotation: list[list[float]]
    residual_rms_m: float | None
    poses: int | None


class MetricsReport(MapReport):
    """The report of :func:`aigtool.report.metrics.compute_metrics`: the map metrics and more."""

    footholds: FootholdReport | NoFootholds
    survey: SurveySection
    build: BuildSection
    parameters: ParametersSection
    notes: list[str]
