"""Comparison of two `.aig` maps for CI (`aigtool diff`): what differs, by how much, and where.

Two maps are compared at two levels:

- **2D**: the combined raster of each map (global map overlaid with the base map's window, the
  rule of :func:`aigtool.grid.globalmap.combined_raster`), over the union of both maps' boxes.
  A cell differs when it is defined (finite elevation) in one map only, when both heights
  differ by more than `tol_height_m`, or when the credibilities differ by more than `tol_cred`.
- **3D**: the base-map layers ``base/occ`` and ``base/cred`` within `tol_cred` (both are
  unitless in [0, 1]), and with `exact` also ``base/count``, ``base/t_last_ns`` and
  ``base/sensor_mask``, exactly. Cells are matched by their world cell index, over the union of
  both windows; a cell outside a map's window counts as never measured (occ 0.5, cred 0, count
  0, ...). Skipped (not a difference) when one map holds no base map.

`exact` sets both tolerances to 0 and additionally requires every layer of the file to be equal
bit for bit (same names, dtypes, shapes and bytes; NaN payloads included) and the meta to be
equal, provenance excepted unless `provenance` is asked for.

Geometry: maps of different geometry (2D or 3D resolution, base-map shape or window origin) are
**different, not an error**: the summary lists the geometry differences and, where the
resolutions agree, the cell comparison still runs over the union of the windows.

The 2D raster is computed here with numpy from the layers (no numba, no gain table): a test pins
it to :func:`~aigtool.grid.globalmap.combined_raster` on real builds.

No terminal I/O: :func:`format_summary` returns the text the CLI prints, and
:func:`write_diff_png` writes the picture (deterministic bytes, as in :mod:`aigtool.report.png`).

The package: :mod:`~aigtool.report.diff.results` (what a comparison finds),
:mod:`~aigtool.report.diff.inputs` (a map file or a build directory, checked),
:mod:`~aigtool.report.diff.cells` (the 2D and 3D cell comparisons),
:mod:`~aigtool.report.diff.compare` (:func:`compare_maps`, :func:`diff_files`),
:mod:`~aigtool.report.diff.summary` (the text) and :mod:`~aigtool.report.diff.picture` (the PNG).

Examples
--------
A map compared with itself (from the repository's root):

>>> from aigtool.report.diff import diff_files, format_summary
>>> d = diff_files("tests/golden/parcours.aig", "tests/golden/parcours.aig")
>>> d.equal
True
>>> print(format_summary(d).splitlines()[2])
equal (tolerance: height 1.000 mm, credibility/occupancy 0.001)
"""

from __future__ import annotations

from aigtool.report.diff.compare import compare_maps, diff_files, model_of
from aigtool.report.diff.inputs import load_diff_input, map_raster, resolve_map_path
from aigtool.report.diff.picture import write_diff_png
from aigtool.report.diff.results import (
    BASE_FIELDS,
    DEFAULT_TOL_CRED,
    DEFAULT_TOL_HEIGHT_M,
    MAX_BOX_CELLS,
    Diff2D,
    Diff3D,
    FieldDiff,
    MapDiff,
)
from aigtool.report.diff.summary import format_summary

__all__ = [
    "BASE_FIELDS", "DEFAULT_TOL_CRED", "DEFAULT_TOL_HEIGHT_M", "MAX_BOX_CELLS", "Diff2D",
    "Diff3D", "FieldDiff", "MapDiff", "compare_maps", "diff_files", "format_summary",
    "load_diff_input", "map_raster", "model_of", "resolve_map_path", "write_diff_png"]
