"""A small tf2-style transform buffer: edges parent -> child sampled over time, chained and interpolated.

A transform ``T_parent_child`` (4x4) maps points in the child frame to the parent frame, as in ROS
``geometry_msgs/TransformStamped`` (``header.frame_id`` = parent, ``child_frame_id`` = child). Static edges
(``/tf_static``) hold at every time; dynamic edges are interpolated between the two samples around the query time
(slerp for the rotation, lerp for the translation), never extrapolated beyond ``tolerance_ns``.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from scipy.spatial.transform import Rotation, Slerp


class TfError(Exception):
    """A lookup that cannot be answered."""


class TfNoPath(TfError):
    """The frames are not connected (or not in the tree at all): no time would help."""


class TfExtrapolation(TfError):
    """The frames are connected, but an edge has no samples around the time asked for."""


def pose_matrix(translation, quat_xyzw) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(np.asarray(quat_xyzw, dtype=float)).as_matrix()
    T[:3, 3] = np.asarray(translation, dtype=float)
    return T


def matrix_to_pose(T) -> tuple[np.ndarray, np.ndarray]:
    """(translation, quaternion xyzw) of a 4x4 rigid transform."""
    T = np.asarray(T, dtype=float)
    return T[:3, 3].copy(), Rotation.from_matrix(T[:3, :3]).as_quat()


@dataclass
class _Edge:
    parent: str
    static: bool = False
    times: list = field(default_factory=list)  # sorted ns
    translations: list = field(default_factory=list)
    quats: list = field(default_factory=list)


class TfBuffer:
    def __init__(self, tolerance_ns: int = 0):
        self.tolerance_ns = int(tolerance_ns)
        self._edges: dict[str, _Edge] = {}  # child -> edge (tf trees give every frame one parent)
        self._sorted = True

    # -- filling ---------------------------------------------------------------------------------------------
    def add(self, parent: str, child: str, t_ns: int, translation, quat_xyzw, static: bool = False) -> None:
        parent, child = parent.lstrip("/"), child.lstrip("/")
        edge = self._edges.get(child)
        if edge is None or (static and not edge.static) or edge.parent != parent:
            # a re-parented frame: the latest declaration wins, as in tf2
            edge = self._edges[child] = _Edge(parent=parent, static=static)
        q = np.asarray(quat_xyzw, dtype=float)
        n = np.linalg.norm(q)
        if not np.isfinite(n) or n < 1e-9:
            raise TfError(f"transform {parent} -> {child} at t={t_ns / 1e9:.6f}s has a zero or invalid quaternion")
        if edge.static:
            edge.times, edge.translations, edge.quats = [0], [np.asarray(translation, dtype=float)], [q / n]
            return
        if edge.times and t_ns < edge.times[-1]:
            self._sorted = False
        edge.times.append(int(t_ns))
        edge.translations.append(np.asarray(translation, dtype=float))
        edge.quats.append(q / n)

    def _sort(self) -> None:
        if self._sorted:
            return
        for e in self._edges.values():
            if e.static or len(e.times) < 2:
                continue
            order = np.argsort(e.times, kind="stable")
            e.times = [e.times[i] for i in order]
            e.translations = [e.translations[i] for i in order]
            e.quats = [e.quats[i] for i in order]
        self._sorted = True

    # -- questions -------------------------------------------------------------------------------------------
    @property
    def frames(self) -> set[str]:
        out = set(self._edges)
        out.update(e.parent for e in self._edges.values())
        return out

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

    def _edge_at(self, child: str, t_ns: int) -> np.ndarray:
        e = self._edges[child]
        if e.static or len(e.times) == 1 and abs(t_ns - e.times[0]) <= self.tolerance_ns:
            return pose_matrix(e.translations[0], e.quats[0])
        times = e.times
        if t_ns < times[0] - self.tolerance_ns or t_ns > times[-1] + self.tolerance_ns:
            raise TfExtrapolation(
                f"no transform {e.parent} -> {child} at t={t_ns / 1e9:.6f}s: /tf has it only from "
                f"{times[0] / 1e9:.6f}s to {times[-1] / 1e9:.6f}s"
            )
        if t_ns <= times[0]:
            return pose_matrix(e.translations[0], e.quats[0])
        if t_ns >= times[-1]:
            return pose_matrix(e.translations[-1], e.quats[-1])
        i = bisect.bisect_right(times, t_ns)  # times[i-1] <= t < times[i]
        t0, t1 = times[i - 1], times[i]
        if t0 == t_ns:
            return pose_matrix(e.translations[i - 1], e.quats[i - 1])
        a = (t_ns - t0) / (t1 - t0)
        tr = (1 - a) * e.translations[i - 1] + a * e.translations[i]
        rot = Slerp([0.0, 1.0], Rotation.from_quat([e.quats[i - 1], e.quats[i]]))([a])[0]
        T = np.eye(4)
        T[:3, :3] = rot.as_matrix()
        T[:3, 3] = tr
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
