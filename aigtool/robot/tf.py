"""A small transform tree: static and latest dynamic transforms, lookups between frames."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from aigtool.robot.transforms import invert_pose, pose_from_quat

F64 = NDArray[np.float64]


def _strip(frame: str) -> str:
    # ROS 1 frames often carry a leading slash ("/laser"); tf2 drops it.
    return frame[1:] if frame.startswith("/") else frame


@dataclass
class TfTree:
    """Transforms parent <- child, static ones and the latest of each dynamic one.

    Frame names are compared without a leading slash.
    """

    edges: dict[str, tuple[str, F64]] = field(default_factory=dict)
    static_children: set[str] = field(default_factory=set)

    def set(self, parent: str, child: str, translation_m: F64, rotation_xyzw: F64,
            static: bool) -> None:
        """Record the transform parent <- child (a child has one parent, the latest wins)."""
        child, parent = _strip(child), _strip(parent)
        if child == parent:
            return
        self.edges[child] = (parent, pose_from_quat(translation_m, rotation_xyzw))
        if static:
            self.static_children.add(child)
        else:
            self.static_children.discard(child)

    def _root_from(self, frame: str) -> tuple[str, F64]:
        """Return the root of `frame`'s tree and the transform root <- frame."""
        acc = np.eye(4)
        seen = {frame}
        while frame in self.edges:
            parent, parent_from_frame = self.edges[frame]
            if parent in seen:  # a cycle in a broken log: stop at the repeat
                break
            acc = parent_from_frame @ acc
            seen.add(parent)
            frame = parent
        return frame, acc

    def lookup(self, target: str, source: str) -> F64 | None:
        """Return target <- source as a 4x4 matrix, or None when the frames are not connected."""
        target, source = _strip(target), _strip(source)
        if target == source:
            return np.eye(4)
        root_t, root_from_target = self._root_from(target)
        root_s, root_from_source = self._root_from(source)
        if root_t != root_s:
            return None
        return invert_pose(root_from_target) @ root_from_source
