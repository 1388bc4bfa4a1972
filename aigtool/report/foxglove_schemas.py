"""JSON schemas of the Foxglove message types the Foxglove export writes (encoding ``jsonschema``).

Foxglove recognises a message type by its schema name (``foxglove.Grid``, ...); with the
``json`` message encoding it decodes a ``bytes`` field from the base64 string its schema marks
with ``"contentEncoding": "base64"``. The names, field names, types and enumeration values here
are those of Foxglove's published schemas (github.com/foxglove/schemas, ``schemas/jsonschema``);
the descriptions are left out, and ``foxglove.SceneEntity`` lists only the primitives this
export draws (spheres, lines, texts), so an entity here is a valid Foxglove entity.
"""

from __future__ import annotations

import json
from typing import Any

__all__ = ["FRAME_TRANSFORMS", "GRID", "NUMERIC_TYPES", "SCENE_UPDATE", "schema_bytes"]

NUMERIC_TYPES = {"UNKNOWN": 0, "UINT8": 1, "INT8": 2, "UINT16": 3, "INT16": 4, "UINT32": 5,
                 "INT32": 6, "FLOAT32": 7, "FLOAT64": 8}
"""``foxglove.NumericType``: the type of a packed field (``foxglove.PackedElementField``)."""

LINE_TYPES = {"LINE_STRIP": 0, "LINE_LOOP": 1, "LINE_LIST": 2}
"""``foxglove.LineType``."""

DELETION_TYPES = {"MATCHING_ID": 0, "ALL": 1}
"""``foxglove.SceneEntityDeletionType``."""


def _obj(title: str | None, **props: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object", "properties": props}
    if title is not None:
        out["title"] = title
    return out


def _array(items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": items}


def _enum(title: str, values: dict[str, int]) -> dict[str, Any]:
    return {"title": title, "oneOf": [{"title": k, "const": v} for k, v in values.items()]}


_NUM = {"type": "number"}
_STR = {"type": "string"}
_BOOL = {"type": "boolean"}
_UINT = {"type": "integer", "minimum": 0}
_NSEC = {"type": "integer", "minimum": 0, "maximum": 999_999_999}
_TIME = {"type": "object", "title": "time", "properties": {"sec": _UINT, "nsec": _NSEC}}
_DURATION = {"type": "object", "title": "duration",
             "properties": {"sec": {"type": "integer"}, "nsec": _NSEC}}
_VEC2 = _obj("foxglove.Vector2", x=_NUM, y=_NUM)
_VEC3 = _obj("foxglove.Vector3", x=_NUM, y=_NUM, z=_NUM)
_POINT3 = _obj("foxglove.Point3", x=_NUM, y=_NUM, z=_NUM)
_QUAT = _obj("foxglove.Quaternion", x=_NUM, y=_NUM, z=_NUM, w=_NUM)
_POSE = _obj("foxglove.Pose", position=_VEC3, orientation=_QUAT)
_COLOR = _obj("foxglove.Color", r=_NUM, g=_NUM, b=_NUM, a=_NUM)
_FIELD = _obj("foxglove.PackedElementField", name=_STR, offset=_UINT,
              type=_enum("foxglove.NumericType", NUMERIC_TYPES))

GRID = _obj("foxglove.Grid", timestamp=_TIME, frame_id=_STR, pose=_POSE, column_count=_UINT,
            cell_size=_VEC2, row_stride=_UINT, cell_stride=_UINT, fields=_array(_FIELD),
            data={"type": "string", "contentEncoding": "base64"})
"""``foxglove.Grid``: a 2D grid of packed cells, row-major (rows along y)."""

_SPHERE = _obj("foxglove.SpherePrimitive", pose=_POSE, size=_VEC3, color=_COLOR)
_LINE = _obj("foxglove.LinePrimitive", type=_enum("foxglove.LineType", LINE_TYPES), pose=_POSE,
             thickness=_NUM, scale_invariant=_BOOL, points=_array(_POINT3), color=_COLOR,
             colors=_array(_COLOR), indices=_array(_UINT))
_TEXT = _obj("foxglove.TextPrimitive", pose=_POSE, billboard=_BOOL, font_size=_NUM,
             scale_invariant=_BOOL, color=_COLOR, text=_STR)
_KEY_VALUE = _obj("foxglove.KeyValuePair", key=_STR, value=_STR)
_ENTITY = _obj("foxglove.SceneEntity", timestamp=_TIME, frame_id=_STR, id=_STR,
               lifetime=_DURATION, frame_locked=_BOOL, metadata=_array(_KEY_VALUE),
               spheres=_array(_SPHERE), lines=_array(_LINE), texts=_array(_TEXT))
_DELETION = _obj("foxglove.SceneEntityDeletion", timestamp=_TIME,
                 type=_enum("foxglove.SceneEntityDeletionType", DELETION_TYPES), id=_STR)

SCENE_UPDATE = _obj("foxglove.SceneUpdate", deletions=_array(_DELETION),
                    entities=_array(_ENTITY))
"""``foxglove.SceneUpdate``: entities to add or replace (by id) and deletions."""

_FRAME_TRANSFORM = _obj("foxglove.FrameTransform", timestamp=_TIME, parent_frame_id=_STR,
                        child_frame_id=_STR, translation=_VEC3, rotation=_QUAT)
FRAME_TRANSFORMS = _obj("foxglove.FrameTransforms", transforms=_array(_FRAME_TRANSFORM))
"""``foxglove.FrameTransforms``: transforms between frames, each with its own time stamp."""


def schema_bytes(schema: dict[str, Any]) -> bytes:
    """Return the schema as the bytes of an MCAP Schema record (canonical JSON, sorted keys).

    Examples
    --------
    >>> schema_bytes(GRID)[:40]
    b'{"properties":{"cell_size":{"properties"'
    """
    return json.dumps(schema, sort_keys=True, separators=(",", ":")).encode()
