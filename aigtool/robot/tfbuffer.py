"""The TF of a whole log: every edge's history, chains between any frames, interpolated lookups.

:class:`TfBuffer` keeps, for each child frame, its parent and every transform parent <- child
the log gives, in stamp order. :meth:`TfBuffer.lookup` joins any two frames of one tree through
their common ancestor (siblings included) and evaluates each moving edge at the requested stamp:
linear in position, slerp in rotation, between the samples on either side. A stamp between two
samples further apart than the gap limit, or before the first or after the last sample by more
than the extrapolation limit, gives no transform and says why (:data:`GAP`,
:data:`EXTRAPOLATION`); within the extrapolation limit the nearest sample holds. Static edges
hold at every stamp. The design, and why it is so, is in docs/frames.md.

Frame names are normalised on both sides, the log's and the config's (:func:`norm_frame`): no
leading slash, and a configured ``tf_prefix`` removed.

Samples carry the position of their record in the apply order (``seq``): a lookup given
``upto`` sees only the samples before that position, which is what a log fed record by record
(``aigtool live``) knows at that record. Without ``upto`` it sees the whole log.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from aigtool.robot.transforms import invert_pose, pose_from_quat, quat_slerp

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

__all__ = ["EXTRAPOLATION", "GAP", "NOT_CONNECTED", "TfBuffer", "TfCycleError", "norm_frame"]

NOT_CONNECTED = "not_connected"
"""A lookup's reason: the frames are in no common tree (or one of them is in no TF message)."""
GAP = "tf_gap"
"""A lookup's reason: the stamp falls between two samples of a moving edge too far apart."""
EXTRAPOLATION = "tf_extrapolation"
"""A lookup's reason: the stamp is before the first or after the last sample of a moving edge."""


class TfCycleError(ValueError):
    """The log's TF has a cycle; the message names a frame on it."""


def norm_frame(frame: str, prefix: str = "") -> str:
    """Return a frame id as aigtool compares it: no leading slash, without ``prefix/``.

    Examples
    --------
    >>> norm_frame("/unit_base"), norm_frame("/robot1/laser", "robot1")
    ('unit_base', 'laser')
    """
    f = frame.lstrip("/")
    p = prefix.strip("/")
    if p and f.startswith(p + "/"):
        f = f[len(p) + 1:]
    return f


@dataclass
class _Edge:
    """One edge parent <- child: its samples (stamps, record positions, translations, quats)."""

    parent: str
    static: bool = True
    t: list[int] = field(default_factory=list)
    seq: list[int] = field(default_factory=list)
    trans: list[F64] = field(default_factory=list)
    quat: list[F64] = field(default_factory=list)
    conflicts: int = 0  # samples with another parent, ignored
    seq_sorted: bool = True  # the record positions ascend in stamp order
    _arrays: tuple[I64, I64, F64, F64] | None = None

    def arrays(self) -> tuple[I64, I64, F64, F64]:
        """Return the samples as arrays sorted by stamp (stable: a repeated stamp keeps order)."""
        if self._arrays is None:
            t = np.asarray(self.t, dtype=np.int64)
            order = np.argsort(t, kind="stable")
            seq = np.asarray(self.seq, dtype=np.int64)[order]
            self.seq_sorted = bool(np.all(np.diff(seq) >= 0))
            self._arrays = (t[order], seq,
                            np.asarray(self.trans, dtype=np.float64).reshape(-1, 3)[order],
                            np.asarray(self.quat, dtype=np.float64).reshape(-1, 4)[order])
        return self._arrays

    def rate_hz(self) -> float | None:
        """Return the edge's mean sample rate (None for a static edge or a single sample)."""
        if self.static or len(self.t) < 2:
            return None
        t = self.arrays()[0]
        span = (int(t[-1]) - int(t[0])) * 1e-9
        return (len(t) - 1) / span if span > 0 else None


@dataclass
class TfBuffer:
    """Every transform of a log, by child frame; lookups between any two frames at any stamp.

    Parameters
    ----------
    max_gap_ns : int
        Two samples of a moving edge further apart than this do not interpolate: a stamp
        between them gives :data:`GAP`.
    max_extrapolation_ns : int
        A stamp at most this far before the first or after the last sample of a moving edge
        takes that sample; further gives :data:`EXTRAPOLATION`.
    prefix : str
        The ``tf_prefix`` removed from every frame name.
    """

    max_gap_ns: int = 500_000_000
    max_extrapolation_ns: int = 100_000_000
    prefix: str = ""
    edges: dict[str, _Edge] = field(default_factory=dict)
    topology: int = 0  # counts the edges made: a chain found before stays valid while equal

    # ------------------------------------------------------------ filling

    def norm(self, frame: str) -> str:
        """Return `frame` normalised (:func:`norm_frame` with this buffer's prefix)."""
        return norm_frame(frame, self.prefix)

    def add(self, parent: str, child: str, translation_m: F64, rotation_xyzw: F64,
            static: bool, t_ns: int, seq: int = -1) -> None:
        """Add one sample of the edge parent <- child (record position `seq` in apply order).

        A child keeps the parent of its first sample; samples naming another parent are
        counted (``conflicts``) and ignored. An edge is static while every sample of it is.
        """
        parent, child = self.norm(parent), self.norm(child)
        if parent == child:
            return
        edge = self.edges.get(child)
        if edge is None:
            edge = self.edges[child] = _Edge(parent)
            self.topology += 1
        elif edge.parent != parent:
            edge.conflicts += 1
            return
        if edge.static and not static:
            edge.static = False
            self.topology += 1
        edge.t.append(int(t_ns))
        edge.seq.append(int(seq))
        edge.trans.append(np.asarray(translation_m, dtype=np.float64))
        edge.quat.append(np.asarray(rotation_xyzw, dtype=np.float64))
        edge._arrays = None

    # ------------------------------------------------------------ the tree

    def frames(self) -> set[str]:
        """Return every frame a transform names, as parent or child."""
        return set(self.edges) | {e.parent for e in self.edges.values()}

    def parent_of(self, frame: str) -> str | None:
        """Return the parent of `frame` (normalised), or None for a root or an unknown frame."""
        edge = self.edges.get(self.norm(frame))
        return None if edge is None else edge.parent

    def is_static(self, frame: str) -> bool:
        """Return whether the edge into `frame` holds one transform for the whole log."""
        edge = self.edges.get(self.norm(frame))
        return edge is None or edge.static

    def rate_hz(self, frame: str) -> float | None:
        """Return the sample rate of the edge into `frame` (None: static, or no edge)."""
        edge = self.edges.get(self.norm(frame))
        return None if edge is None else edge.rate_hz()

    def check_cycles(self) -> None:
        """Raise TfCycleError naming a frame on a cycle of parent links, if there is one."""
        done: set[str] = set()
        for start in sorted(self.edges):
            path: list[str] = []
            on_path: set[str] = set()
            f: str | None = start
            while f is not None and f not in done:
                if f in on_path:
                    loop = path[path.index(f):] + [f]
                    raise TfCycleError(f"TF has a cycle through frame '{f}': "
                                       + " -> ".join(reversed(loop)))
                path.append(f)
                on_path.add(f)
                f = self.parent_of(f)
            done |= on_path

    def ancestors(self, frame: str) -> list[str]:
        """Return `frame` and its ancestors up to the root, nearest first (stops at a cycle)."""
        f = self.norm(frame)
        out = [f]
        seen = {f}
        while (p := self.parent_of(f)) is not None and p not in seen:
            out.append(p)
            seen.add(p)
            f = p
        return out

    def chain(self, target: str, source: str) -> list[str] | None:
        """Return the frames from `target` to `source` through their common ancestor, or None.

        Both ends included (``[a]`` when they are the same frame); None when no tree holds both.
        """
        target, source = self.norm(target), self.norm(source)
        if target == source:
            return [target]
        up_t, up_s = self.ancestors(target), self.ancestors(source)
        common = next((f for f in up_s if f in set(up_t)), None)
        if common is None:
            return None
        return up_t[:up_t.index(common) + 1] + list(reversed(up_s[:up_s.index(common)]))

    def connected(self, target: str, source: str) -> bool:
        """Return whether one tree holds both frames."""
        return self.chain(target, source) is not None

    # ------------------------------------------------------------ lookups

    def _edge_at(self, edge: _Edge, t_ns: int, upto: int | None) -> F64 | str:
        """Return parent <- child at `t_ns` (4x4), or the reason there is none."""
        t, seq, trans, quat = edge.arrays()
        if upto is not None and len(seq) and seq[-1] >= upto:
            if edge.seq_sorted:  # the usual case: stamps in record order, a prefix is known
                n = int(np.searchsorted(seq, upto, side="left"))
                t, trans, quat = t[:n], trans[:n], quat[:n]
            else:
                known = seq < upto
                t, trans, quat = t[known], trans[known], quat[known]
        if len(t) == 0:
            return NOT_CONNECTED
        if edge.static:
            return pose_from_quat(trans[-1], quat[-1])
        i = int(np.searchsorted(t, t_ns, side="right"))  # t[i-1] <= t_ns < t[i]
        if i == 0:
            if int(t[0]) - t_ns > self.max_extrapolation_ns:
                return EXTRAPOLATION
            return pose_from_quat(trans[0], quat[0])
        if i == len(t):
            if t_ns - int(t[-1]) > self.max_extrapolation_ns:
                return EXTRAPOLATION
            return pose_from_quat(trans[-1], quat[-1])
        t0, t1 = int(t[i - 1]), int(t[i])
        if t0 == t_ns:
            return pose_from_quat(trans[i - 1], quat[i - 1])
        if t1 - t0 > self.max_gap_ns:
            return GAP
        u = (t_ns - t0) / (t1 - t0)
        p = trans[i - 1] + u * (trans[i] - trans[i - 1])
        return pose_from_quat(p, quat_slerp(quat[i - 1], quat[i], u))

    def _root_from(self, frames: list[str], t_ns: int, upto: int | None) -> F64 | str:
        """Return top <- frames[0] along the upward list `frames`, or the reason there is none."""
        acc = np.eye(4)
        for child in frames[:-1]:
            m = self._edge_at(self.edges[child], t_ns, upto)
            if isinstance(m, str):
                return m
            acc = m @ acc
        return acc

    def lookup(self, target: str, source: str, t_ns: int,
               upto: int | None = None) -> tuple[F64 | None, str]:
        """Return (target <- source at `t_ns` as a 4x4 matrix, "") or (None, the reason).

        The reason is :data:`NOT_CONNECTED`, :data:`GAP` or :data:`EXTRAPOLATION`. `upto`: see
        only the samples of records before this position in the apply order.
        """
        chain = self.chain(target, source)
        if chain is None:
            return None, NOT_CONNECTED
        if len(chain) == 1:
            return np.eye(4), ""
        ups_t, ups_s = self.ancestors(chain[0]), self.ancestors(chain[-1])
        common = next(f for f in ups_s if f in set(ups_t))
        a = self._root_from(ups_t[:ups_t.index(common) + 1], t_ns, upto)
        if isinstance(a, str):
            return None, a
        b = self._root_from(ups_s[:ups_s.index(common) + 1], t_ns, upto)
        if isinstance(b, str):
            return None, b
        return invert_pose(a) @ b, ""
