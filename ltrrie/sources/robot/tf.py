"""A small tf2-style transform buffer: edges parent -> child sampled over time, chained and interpolated.

A transform ``T_parent_child`` (4x4) maps points in the child frame to the parent frame, as in ROS
``geometry_msgs/TransformStamped`` (``header.frame_id`` = parent, ``child_frame_id`` = child). Static edges
(``/tf_static``) hold at every time; dynamic edges are interpolated between the two samples around the query time
(slerp for the rotation, lerp for the translation), never extrapolated beyond ``tolerance_ns``.

Samples are kept compactly (one int64 and seven float64 per sample), and a streaming reader can drop the ones it
will not ask about again (:meth:`TfBuffer.prune`), so a long log's tf costs bounded memory.
"""
from __future__ import annotations

import bisect
import math
from array import array
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from scipy.spatial.transform import Rotation


class TfError(Exception):
    """A lookup that cannot be answered."""


class TfNoPath(TfError):
    """The frames are not connected (or not in the tree at all): no time would help."""


class TfExtrapolation(TfError):
    """The frames are connected, but an edge has no samples around the time asked for."""


def quat_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """3x3 rotation of a unit quaternion (x, y, z, w)."""
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def pose_matrix(translation, quat_xyzw) -> np.ndarray:
    q = np.asarray(quat_xyzw, dtype=float)
    q = q / np.linalg.norm(q)
    T = np.eye(4)
    T[:3, :3] = quat_matrix(*q)
    T[:3, 3] = np.asarray(translation, dtype=float)
    return T


def matrix_to_pose(T) -> tuple[np.ndarray, np.ndarray]:
    """(translation, quaternion xyzw) of a 4x4 rigid transform."""
    T = np.asarray(T, dtype=float)
    return T[:3, 3].copy(), Rotation.from_matrix(T[:3, :3]).as_quat()


def _slerp(q0, q1, a: float) -> tuple:
    """Shortest-arc spherical interpolation of unit quaternions (as scipy's Slerp)."""
    d = q0[0] * q1[0] + q0[1] * q1[1] + q0[2] * q1[2] + q0[3] * q1[3]
    if d < 0:
        q1, d = [-c for c in q1], -d
    if d > 0.9999995:  # nearly equal: normalised lerp is exact to rounding
        q = [(1 - a) * c0 + a * c1 for c0, c1 in zip(q0, q1)]
    else:
        th = math.acos(d)
        s = math.sin(th)
        w0, w1 = math.sin((1 - a) * th) / s, math.sin(a * th) / s
        q = [w0 * c0 + w1 * c1 for c0, c1 in zip(q0, q1)]
    n = math.sqrt(sum(c * c for c in q))
    return tuple(c / n for c in q)


@dataclass
class _Edge:
    parent: str
    static: bool = False
    times: array = field(default_factory=lambda: array("q"))  # ns, sorted once _sort has run
    values: array = field(default_factory=lambda: array("d"))  # 7 per sample: tx ty tz qx qy qz qw

    def sample(self, i: int) -> tuple:
        return tuple(self.values[7 * i: 7 * i + 7])

    def matrix(self, i: int) -> np.ndarray:
        v = self.sample(i)
        T = np.eye(4)
        T[:3, :3] = quat_matrix(*v[3:])
        T[:3, 3] = v[:3]
        return T


class TfBuffer:
    def __init__(self, tolerance_ns: int = 0):
        self.tolerance_ns = int(tolerance_ns)
        self._edges: dict[str, _Edge] = {}  # child -> edge (tf trees give every frame one parent)
        self._frames: set[str] = set()
        self._sorted = True

    # -- filling ---------------------------------------------------------------------------------------------
    def add(self, parent: str, child: str, t_ns: int, translation, quat_xyzw, static: bool = False) -> None:
        parent, child = parent.lstrip("/"), child.lstrip("/")
        edge = self._edges.get(child)
        if edge is None or (static and not edge.static) or edge.parent != parent:
            # a re-parented frame: the latest declaration wins, as in tf2
            edge = self._edges[child] = _Edge(parent=parent, static=static)
            self._frames = set(self._edges) | {e.parent for e in self._edges.values()}
        qx, qy, qz, qw = (float(c) for c in quat_xyzw)
        n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        if not math.isfinite(n) or n < 1e-9:
            raise TfError(f"transform {parent} -> {child} at t={t_ns / 1e9:.6f}s has a zero or invalid quaternion")
        row = [float(translation[0]), float(translation[1]), float(translation[2]), qx / n, qy / n, qz / n, qw / n]
        if edge.static:
            edge.times, edge.values = array("q", [0]), array("d", row)
            return
        if edge.times and t_ns < edge.times[-1]:
            self._sorted = False
        edge.times.append(int(t_ns))
        edge.values.extend(row)

    def _sort(self) -> None:
        if self._sorted:
            return
        for e in self._edges.values():
            if e.static or len(e.times) < 2:
                continue
            order = np.argsort(np.asarray(e.times), kind="stable")
            vals = np.asarray(e.values).reshape(-1, 7)[order]
            e.times = array("q", np.asarray(e.times)[order].tolist())
            e.values = array("d", vals.ravel().tolist())
        self._sorted = True

    def prune(self, before_ns: int) -> None:
        """Forget the samples no lookup at or after ``before_ns`` needs (each edge keeps its last sample before
        that time, for interpolation)."""
        self._sort()
        for e in self._edges.values():
            if e.static:
                continue
            i = bisect.bisect_right(e.times, before_ns) - 1
            if i > 0:
                del e.times[:i]
                del e.values[: 7 * i]

    def samples(self) -> int:
        return sum(len(e.times) for e in self._edges.values())

    # -- questions -------------------------------------------------------------------------------------------
    @property
    def frames(self) -> set[str]:
        return self._frames

    def roots(self) -> list[str]:
        return sorted(f for f in self.frames if f not in self._edges)

    def parent(self, frame: str) -> Optional[str]:
        e = self._edges.get(frame.lstrip("/"))
        return e.parent if e else None

    def chain(self, frame: str) -> list[str]:
        """The frame and its ancestors up to the root: [frame, parent, grandparent, ..., root]."""
        out = [frame.lstrip("/")]
        seen = {out[0]}
        while (p := self.parent(out[-1])) is not None:
            if p in seen:
                raise TfError(f"the tf tree has a cycle through {p!r}")
            out.append(p)
            seen.add(p)
        return out

    def covers(self, frame: str, t_ns: int) -> bool:
        """Whether every edge from ``frame`` up to its root has a sample at or after ``t_ns`` (or is static): a
        streaming reader waits for this before it asks for a pose at ``t_ns``."""
        f = frame.lstrip("/")
        if f not in self._frames:
            return False
        for _ in range(len(self._edges) + 1):
            e = self._edges.get(f)
            if e is None:
                return True
            if not e.static and (not e.times or e.times[-1] < t_ns):
                return False
            f = e.parent
        return False  # a cycle

    def _edge_at(self, child: str, t_ns: int) -> np.ndarray:
        e = self._edges[child]
        times = e.times
        if e.static or len(times) == 1 and abs(t_ns - times[0]) <= self.tolerance_ns:
            return e.matrix(0)
        if t_ns < times[0] - self.tolerance_ns or t_ns > times[-1] + self.tolerance_ns:
            raise TfExtrapolation(
                f"no transform {e.parent} -> {child} at t={t_ns / 1e9:.6f}s: /tf has it only from "
                f"{times[0] / 1e9:.6f}s to {times[-1] / 1e9:.6f}s"
            )
        if t_ns <= times[0]:
            return e.matrix(0)
        if t_ns >= times[-1]:
            return e.matrix(len(times) - 1)
        i = bisect.bisect_right(times, t_ns)  # times[i-1] <= t < times[i]
        t0, t1 = times[i - 1], times[i]
        if t0 == t_ns:
            return e.matrix(i - 1)
        a = (t_ns - t0) / (t1 - t0)
        v0, v1 = e.sample(i - 1), e.sample(i)
        T = np.eye(4)
        T[:3, :3] = quat_matrix(*_slerp(v0[3:], v1[3:], a))
        T[:3, 3] = [(1 - a) * v0[k] + a * v1[k] for k in range(3)]
        return T

    def lookup(self, target: str, source: str, t_ns: int) -> np.ndarray:
        """``T_target_source`` at ``t_ns``: maps points in ``source`` to ``target`` (target must be an ancestor
        of source, or share an ancestor with it)."""
        target, source = target.lstrip("/"), source.lstrip("/")
        self._sort()
        if source not in self.frames:
            raise TfNoPath(f"frame {source!r} is not in the tf tree (frames: {sorted(self.frames)})")
        if target not in self.frames:
            raise TfNoPath(f"frame {target!r} is not in the tf tree (frames: {sorted(self.frames)})")
        up_s = self.chain(source)
        up_t = self.chain(target)
        common = next((f for f in up_s if f in set(up_t)), None)
        if common is None:
            raise TfNoPath(
                f"no tf path from {target!r} to {source!r}: {source!r} hangs under {up_s[-1]!r}, "
                f"{target!r} under {up_t[-1]!r}"
            )
        T_common_source = np.eye(4)
        for child in up_s[: up_s.index(common)]:  # source, ..., just below common
            T_common_source = self._edge_at(child, t_ns) @ T_common_source
        if common == target:
            return T_common_source
        T_common_target = np.eye(4)
        for child in up_t[: up_t.index(common)]:
            T_common_target = self._edge_at(child, t_ns) @ T_common_target
        return np.linalg.inv(T_common_target) @ T_common_source

    def default_world(self, camera_frame: str, preferred=("map", "odom")) -> str:
        """``map``, else ``odom``, else the root of the camera's tree."""
        chain = self.chain(camera_frame) if camera_frame.lstrip("/") in self.frames else []
        for name in preferred:
            if name in chain or (not chain and name in self.frames):
                return name
        if chain:
            return chain[-1]
        roots = self.roots()
        if len(roots) == 1:
            return roots[0]
        raise TfError(f"cannot choose a world frame: the tf tree has roots {roots}; pass --frame")
