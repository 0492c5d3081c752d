"""Meshes of the demo homes: everything is made of rectangles (boxes, prisms) and a few triangle fans.

A :class:`MeshBuilder` collects rectangles first (origin ``o``, edges ``u`` and ``v``; the face normal is u x v)
and tessellates them at the end, so that one cell size subdivides every surface: coarse for ``small`` homes,
chosen to reach about a million triangles for ``large`` ones.

UVs are written in the glTF convention: (0, 0) = top-left of the image, v down. A rectangle is either tiled with
a material texture (``tile``: one texture repeat per ``TILE_M`` metres, with an offset) or mapped onto a
rectangle of an atlas (``cell``: (u0, v0, u1, v1)).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

TILE_M = 1.6  # metres of surface per texture repeat


def yaw_matrix(quarter_turns: int) -> np.ndarray:
    """Rotation about +z by a multiple of 90 degrees (exact integers, so boxes stay axis-aligned)."""
    c, s = [(1, 0), (0, 1), (-1, 0), (0, -1)][quarter_turns % 4]
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)


@dataclass
class Placement:
    """local -> world: world = R @ local + t."""

    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def point(self, p) -> np.ndarray:
        return self.R @ np.asarray(p, np.float64) + self.t

    def vector(self, v) -> np.ndarray:
        return self.R @ np.asarray(v, np.float64)


IDENTITY = Placement()


@dataclass
class MeshData:
    """One material's triangles: float32 positions (V, 3), glTF uv (V, 2), uint32 faces (F, 3), int32 ids (F,)."""

    positions: np.ndarray
    uv: np.ndarray
    faces: np.ndarray
    instance: np.ndarray


class MeshBuilder:
    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        # rectangles: o, u, v, material, instance, uv mode ("tile", off_u, off_v) or ("cell", u0, v0, u1, v1)
        self._rects: list[tuple] = []
        # raw triangles: (positions (n*3, 3), uv (n*3, 2), material, instance)
        self._tris: list[tuple] = []

    # --- primitives ---------------------------------------------------------------------------------------
    def rect(self, o, u, v, material: str, instance: int, uv=None, at: Placement = IDENTITY) -> None:
        if uv is None:
            uv = ("tile", float(self.rng.random() * TILE_M), float(self.rng.random() * TILE_M))
        self._rects.append((at.point(o), at.vector(u), at.vector(v), material, int(instance), uv))

    def box(self, lo, hi, material: str, instance: int, at: Placement = IDENTITY, cell=None, skip=()) -> None:
        """An axis-aligned box in local coordinates, outward normals; ``skip`` names faces left out (-z, +y, ...).

        ``cell``: an atlas rectangle used for every face (objects), else the material tiles."""
        (x0, y0, z0), (x1, y1, z1) = lo, hi
        dx, dy, dz = x1 - x0, y1 - y0, z1 - z0
        faces = {
            "+x": ((x1, y0, z0), (0, dy, 0), (0, 0, dz)),
            "-x": ((x0, y1, z0), (0, -dy, 0), (0, 0, dz)),
            "+y": ((x1, y1, z0), (-dx, 0, 0), (0, 0, dz)),
            "-y": ((x0, y0, z0), (dx, 0, 0), (0, 0, dz)),
            "+z": ((x0, y0, z1), (dx, 0, 0), (0, dy, 0)),
            "-z": ((x0, y1, z0), (dx, 0, 0), (0, -dy, 0)),
        }
        off = ("tile", float(self.rng.random() * TILE_M), float(self.rng.random() * TILE_M))
        for name, (o, u, v) in faces.items():
            if name not in skip:
                self.rect(o, u, v, material, instance, ("cell",) + tuple(cell) if cell is not None else off, at)

    def cylinder(self, centre_bottom, radius: float, height: float, material: str, instance: int, cell,
                 at: Placement = IDENTITY, sides: int = 12, caps=(True, True)) -> None:
        """An upright prism with ``sides`` faces (a multiple of 4, first vertex on +x, so its bounding box is the
        circle's) mapped around the atlas ``cell``; caps are triangle fans."""
        cx, cy, z0 = centre_bottom
        ang = np.arange(sides + 1) * (2 * np.pi / sides)
        ring = np.stack([cx + radius * np.cos(ang), cy + radius * np.sin(ang)], 1)
        u0, v0, u1, v1 = cell
        for k in range(sides):
            a, b = ring[k], ring[k + 1]
            s0, s1 = u0 + (u1 - u0) * k / sides, u0 + (u1 - u0) * (k + 1) / sides
            self.rect((a[0], a[1], z0), (b[0] - a[0], b[1] - a[1], 0), (0, 0, height), material, instance,
                      ("cell", s0, v0, s1, v1), at)
        mu, mv, r_uv = (u0 + u1) / 2, (v0 + v1) / 2, (u1 - u0) / 2
        for top, z in ((False, z0), (True, z0 + height)):
            if not caps[int(top)]:
                continue
            c = at.point((cx, cy, z))
            pts = np.array([at.point((p[0], p[1], z)) for p in ring])
            uvs = np.stack([mu + r_uv * np.cos(ang), mv + r_uv * np.sin(ang)], 1)
            tri_p, tri_uv = [], []
            for k in range(sides):
                i, j = (k, k + 1) if top else (k + 1, k)
                tri_p += [c, pts[i], pts[j]]
                tri_uv += [(mu, mv), uvs[i], uvs[j]]
            self._tris.append((np.array(tri_p), np.array(tri_uv), material, int(instance)))

    # --- tessellation -------------------------------------------------------------------------------------
    def _edge_lengths(self) -> tuple[np.ndarray, np.ndarray]:
        n = len(self._rects)
        lu = np.linalg.norm(np.array([r[1] for r in self._rects]).reshape(n, 3), axis=1)
        lv = np.linalg.norm(np.array([r[2] for r in self._rects]).reshape(n, 3), axis=1)
        return lu, lv

    @staticmethod
    def _divisions(lu: np.ndarray, lv: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
        """Cells along u and v of each rectangle (at least one; cell = inf: no subdivision)."""
        if not math.isfinite(cell):
            return np.ones(len(lu), int), np.ones(len(lv), int)
        return np.maximum(1, np.ceil(lu / cell - 1e-6)).astype(int), np.maximum(1, np.ceil(lv / cell - 1e-6)).astype(int)

    def triangle_count(self, cell: float, lengths=None) -> int:
        nu, nv = self._divisions(*(lengths or self._edge_lengths()), cell)
        return int(2 * (nu * nv).sum() + sum(len(t[0]) // 3 for t in self._tris))

    def cell_for(self, target_triangles: int) -> float:
        """The cell size whose tessellation comes closest to ``target_triangles`` (bisection in log space)."""
        lengths = self._edge_lengths()
        lo, hi = 0.002, 10.0
        for _ in range(40):
            mid = math.sqrt(lo * hi)
            if self.triangle_count(mid, lengths) > target_triangles:
                lo = mid
            else:
                hi = mid
        return hi

    def build(self, cell: float, materials: list[str]) -> dict[str, MeshData]:
        """Tessellate every rectangle into nu x nv cells; returns the triangles of each material (in
        ``materials`` order, materials without triangles left out). Rectangles of one material and one
        (nu, nv) are tessellated together; within a material the order is (nu, nv), then insertion order."""
        lu, lv = self._edge_lengths()
        nu_all, nv_all = self._divisions(lu, lv, cell)
        n = len(self._rects)
        O = np.array([r[0] for r in self._rects]).reshape(n, 3)
        U = np.array([r[1] for r in self._rects]).reshape(n, 3)
        V = np.array([r[2] for r in self._rects]).reshape(n, 3)
        mat_of = np.array([materials.index(r[3]) for r in self._rects], int)
        inst_of = np.array([r[4] for r in self._rects], np.int64)
        tile = np.array([r[5][0] == "tile" for r in self._rects], bool)
        uvp = [r[5][1:] for r in self._rects]  # tile: (offset u, offset v); cell: (u0, v0, u1, v1)
        out = {}
        for mi, mat in enumerate(materials):
            chunks = []
            sel = np.flatnonzero(mat_of == mi)
            keys = sorted(set(zip(nu_all[sel].tolist(), nv_all[sel].tolist())))
            for nu, nv in keys:
                g = sel[(nu_all[sel] == nu) & (nv_all[sel] == nv)]
                s = np.linspace(0.0, 1.0, nu + 1)
                t = np.linspace(0.0, 1.0, nv + 1)
                S, T = (a.reshape(-1) for a in np.meshgrid(s, t, indexing="ij"))  # (m,) with m = (nu+1)(nv+1)
                P = O[g, None, :] + S[None, :, None] * U[g, None, :] + T[None, :, None] * V[g, None, :]
                uv = np.empty((len(g), len(S), 2))
                for k, ri in enumerate(g):
                    if tile[ri]:
                        ou, ov = uvp[ri]
                        uv[k, :, 0] = (S * lu[ri] + ou) / TILE_M
                        uv[k, :, 1] = (T * lv[ri] + ov) / TILE_M
                    else:
                        u0, v0, u1, v1 = uvp[ri]
                        uv[k, :, 0] = u0 + S * (u1 - u0)
                        uv[k, :, 1] = v1 - T * (v1 - v0)  # world "up" the rectangle = up the image
                idx = np.arange(len(S)).reshape(nu + 1, nv + 1)
                a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
                c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
                f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
                faces = f[None, :, :] + (np.arange(len(g)) * len(S))[:, None, None]
                chunks.append((P.reshape(-1, 3), uv.reshape(-1, 2), faces.reshape(-1, 3), np.repeat(inst_of[g], len(f))))
            for p, uv, m, inst in self._tris:
                if m == mat:
                    chunks.append((p, uv, np.arange(len(p)).reshape(-1, 3), np.full(len(p) // 3, inst)))
            if not chunks:
                continue
            offsets = np.cumsum([0] + [len(c[0]) for c in chunks])
            out[mat] = MeshData(
                positions=np.concatenate([c[0] for c in chunks]).astype(np.float32),
                uv=np.concatenate([c[1] for c in chunks]).astype(np.float32),
                faces=np.concatenate([c[2] + off for c, off in zip(chunks, offsets)]).astype(np.uint32),
                instance=np.concatenate([c[3] for c in chunks]).astype(np.int32),
            )
        return out
