"""The build's summary: summary.json's content and the error of a build that mapped nothing.

Kept apart from :mod:`aigtool.build`, which drives the build; both describe the same run
(docs/pipeline.md, "Outputs").
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from aigtool.pipeline import Pipeline

__all__ = ["build_summary", "no_usable_sensor", "pose_summary"]


def no_usable_sensor(log_path: Path, pipe: Pipeline, log_format: str = "",
                     defects: Any = None) -> str:
    """Return the one-line error of a build that mapped nothing, saying why (docs/pipeline.md)."""
    seen = {k: v for k, v in pipe.counts.items() if v.readings}
    if not seen:
        why = ""
        if log_format == "serial" and defects is not None:
            # Say what the bytes were: a stream of nothing but garbage or of another protocol
            # version decodes to no frame at all.
            parts = [f"{defects.frames_decoded} frames decoded", f"{defects.bytes_skipped} bytes "
                     f"skipped", f"{defects.crc_errors} CRC errors", *defects.notes]
            why = f" ({', '.join(parts)})"
        return (f"{log_path}: no usable sensor: no laser or IR range, scan, point cloud or foot "
                f"force in {pipe.records_seen} records{why}")
    why = "; ".join(f"{k}: {v.readings} readings, {v.dropped_out_of_range} out of range, "
                    f"{v.dropped_no_pose} without pose, {v.dropped_no_geometry} without a "
                    f"sensor mount" for k, v in seen.items())
    drops = [f"{k}: {v.dropped_tf_gap} in a TF gap, {v.dropped_tf_extrapolation} outside TF's "
             f"time span" for k, v in seen.items()
             if v.dropped_tf_gap or v.dropped_tf_extrapolation]
    if drops:
        why += "; " + "; ".join(drops)
    if pipe.unmounted_frames and pipe.chain is not None:
        why += "; " + "; ".join(pipe.chain.why_not(f) for f in sorted(pipe.unmounted_frames))
    elif pipe.unmounted_frames:
        frames = ", ".join(sorted(pipe.unmounted_frames))
        why += (f"; frame(s) {frames} not connected to {pipe.cfg.pose.body_frame} by /tf or "
                f"/tf_static (`aigtool info {log_path}` suggests a [pose] config)")
    return f"{log_path}: no usable sensor: nothing could be mapped ({why})"


def build_summary(pipe: Pipeline, log_path: Path, log_format: str, defects: Any, late: int,
                  raster: Any, prov: dict[str, str], duration_s: float) -> dict[str, Any]:
    """Return summary.json's content: the log, the pose, each sensor, the map (docs/pipeline.md)."""
    cred = np.asarray(raster.credibility, dtype=np.float64)
    defined = np.isfinite(raster.elevation_m)
    classified = defined & (cred >= pipe.cfg.grid.cred_min)
    cd = cred[defined]
    return {
        "log": {"path": str(log_path), "absolute_path": str(log_path.absolute()),
                "format": log_format, "duration_s": round(duration_s, 3),
                "records": pipe.records_seen, "late_records_dropped": late,
                "bytes_skipped": defects.bytes_skipped, "crc_errors": defects.crc_errors,
                "time_backwards": defects.time_backwards, "notes": list(defects.notes)},
        "pose_source": pipe.pose_source,
        "world_frame": pipe.cfg.pose.world_frame,
        **pose_summary(pipe),
        "sensors": pipe.summary()["sensors"],
        "map": {
            "cells_defined": int(defined.sum()),
            "cells_classified": int(classified.sum()),
            "cells_unclassified": int((defined & ~classified).sum()),
            "credibility_mean": round(float(cd.mean()), 6) if cd.size else None,
            "credibility_median": round(float(np.median(cd)), 6) if cd.size else None,
            "credibility_p10": round(float(np.percentile(cd, 10)), 6) if cd.size else None,
            "credibility_p90": round(float(np.percentile(cd, 90)), 6) if cd.size else None,
            "resolution_m": raster.resolution_m,
            "extent_cells": list(raster.elevation_m.shape),
        },
        "liftoffs": len(pipe.liftoffs),
        "provenance": prov,
    }


def pose_summary(pipe: Pipeline) -> dict[str, Any]:
    """Return the ``pose`` section of summary.json for the tf and odometry sources (else none)."""
    plan = pipe.pose_plan
    if plan is None or plan.source == "legs":
        return {}
    return {"pose": {"why": plan.why, "chain": plan.chain}}
