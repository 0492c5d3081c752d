"""``semantic``: ground-truth detections from the rendered instance-id images and the scene's labelled objects.

Per view, one compiled pass over the id image (:func:`ltrrie.stages.detect.kernels.instance_stats`: pixel counts
and tight boxes of every labelled id) gives every visible instance; instances whose scene object has a vocabulary
class and role become detections (score 1). Visible fraction and truncation: :mod:`ltrrie.stages.detect.visibility`
(the instance's own triangles when the scene geometry loads, all instances of a view at once, else its 3D box).
The views run on the worker's threads (``$LTRRIE_THREADS``), in view order in the output: the compiled per-view
passes release the GIL, so one view's run beside another's Python (one home's detect 0.59 -> 0.46 s on 2 cores).
"""
from __future__ import annotations

from typing import Callable, Literal, Optional

import numpy as np
from pydantic import Field

from ltrrie.core.errors import InputError
from ltrrie.core.records import Detection, Scene
from ltrrie.geometry.raycast import thread_count
from ltrrie.stages.detect.base import Detector, DetectorOptions, ViewData
from ltrrie.stages.detect.visibility import InstanceMeshes, Visibility, aabb_visibility


class SemanticOptions(DetectorOptions):
    visibility: Literal["auto", "mesh", "aabb", "none"] = Field(
        "auto", description="auto: the instance's triangles when the scene geometry loads, else its 3D box; "
        "mesh: require the geometry; aabb: always the 3D-box estimate; none: leave visible fraction unset")
    max_rays_per_object: int = Field(10000, ge=16, description="rays cast per instance and view at most (larger "
                                     "projections are sampled on a regular pixel grid)")
    min_pixels: int = Field(1, ge=1, description="ignore instances with fewer visible pixels")
    near: float = Field(0.01, gt=0, description="near plane (m) for projecting 3D boxes")


def load_geometry(scene: Scene):
    """The scene's LoadedScene through the scene loaders (``ltrrie.sources.load_scene``)."""
    from ltrrie import sources as scenes

    loader = getattr(scenes, "load_scene", None)
    if loader is None:
        raise RuntimeError("ltrrie.sources.load_scene is not available")
    return loader(scene)


class SemanticDetector(Detector):
    name = "semantic"
    Options = SemanticOptions

    def __init__(self, options: Optional[SemanticOptions] = None, geometry_loader: Optional[Callable] = None,
                 **kwargs):
        super().__init__(options, **kwargs)
        self.geometry_loader = geometry_loader or load_geometry
        self.note: Optional[str] = None  # why the mesh method was not used, for the stage summary
        self._meshes_env: Optional[str] = None
        self._meshes: Optional[InstanceMeshes] = None

    def _instance_meshes(self, scene: Scene) -> Optional[InstanceMeshes]:
        """The current environment's per-instance meshes (one environment is kept at a time)."""
        if self.options.visibility not in ("auto", "mesh"):
            return None
        if self._meshes_env != scene.env_id:
            meshes, note = None, None
            try:
                meshes = InstanceMeshes.from_loaded_scene(self.geometry_loader(scene))
                if meshes is None:
                    note = "the scene has no semantic mesh"
            except Exception as e:  # the fallback is recorded on every detection and in the summary
                note = f"geometry did not load ({type(e).__name__}: {e})"
            if note and self.options.visibility == "mesh":
                raise InputError(scene.files.get("mesh", scene.scene_id), f"visibility=mesh: {note}")
            self.note = None if note is None else f"visible fraction from 3D boxes: {note}"
            self._meshes_env, self._meshes = scene.env_id, meshes
        return self._meshes

    def detect(self, views: list[ViewData], scene: Scene) -> list[Detection]:
        """The views' detections, in view order. The views run on ``$LTRRIE_THREADS`` threads (the build's threads
        per worker; all cores where unset): the per-view kernels release the GIL, so one view's compiled passes run
        beside another's Python."""
        objects = {o.instance_id: o for o in scene.objects if o.class_ and o.role}
        if not objects:
            return []
        order = sorted(i for i in objects if i > 0)
        dense = np.full(max(objects) + 1, -1, dtype=np.int64)
        dense[order] = np.arange(len(order))
        order_arr = np.asarray(order, dtype=np.int64)
        self._instance_meshes(scene)  # the environment's instance meshes made once, before the threads share them

        def one(view: ViewData) -> list[Detection]:
            return self._detect_view(view, scene, objects, dense, order_arr)

        threads = min(len(views), thread_count())
        if threads <= 1:
            per_view = [one(v) for v in views]
        else:
            from concurrent.futures import ThreadPoolExecutor

            with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="ltrrie-detect") as pool:
                per_view = list(pool.map(one, views))  # in view order; the first failing view's error
        return [d for ds in per_view for d in ds]

    def _detect_view(self, view: ViewData, scene: Scene, objects: dict, dense: np.ndarray,
                     order_arr: np.ndarray) -> list[Detection]:
        from ltrrie.stages.detect.kernels import instance_stats

        ids = view.instances()
        if ids is None:
            raise InputError(view.env_dir / "views.jsonl",
                             f"view {view.view_id} has no instance image: the semantic detector needs one")
        n = len(order_arr)
        counts = np.zeros(n, dtype=np.int64)
        boxes = np.empty((n, 4), dtype=np.int64)
        if n:
            instance_stats(np.ascontiguousarray(ids), dense, counts, boxes)
        keep = np.nonzero(counts >= self.options.min_pixels)[0]
        if len(keep) == 0:
            return []
        present = order_arr[keep].tolist()
        px = counts[keep].tolist()
        bb = boxes[keep].tolist()
        objs = [objects[iid] for iid in present]
        vis = self._visibilities(scene, objs, view, px)
        return [Detection(
            view_id=view.view_id, env_id=scene.env_id, class_=obj.class_, role=obj.role,
            bbox=[float(c0), float(r0), float(c1 + 1), float(r1 + 1)], score=1.0,
            instance_id=iid, visible_fraction=None if v.fraction is None else round(v.fraction, 4),
            truncated=v.truncated, detector=self.name, area_px=n_px,
            visible_method=v.method,
        ) for iid, obj, n_px, (r0, c0, r1, c1), v in zip(present, objs, px, bb, vis)]

    def _visibilities(self, scene: Scene, objs: list, view: ViewData, visible_px: list[int]) -> list[Visibility]:
        """The visible fraction and truncation of the instances of one view: from their own triangles, the mesh
        ones together (:meth:`InstanceMeshes.visibilities`), else (no triangles, or none of them hit) from their 3D
        box (:func:`aabb_visibility`)."""
        opts = self.options
        if opts.visibility == "none":
            return [Visibility(None, None, None) for _ in objs]
        meshes = self._instance_meshes(scene)
        out: list = [None] * len(objs)
        if meshes is not None:
            sel = [k for k, o in enumerate(objs) if meshes.has(o.instance_id)]
            got = meshes.visibilities([objs[k].instance_id for k in sel], [objs[k].aabb for k in sel], view.record,
                                      [visible_px[k] for k in sel], opts.max_rays_per_object, opts.near)
            for k, v in zip(sel, got):
                if v.method is not None:
                    out[k] = v
                # else its triangles gave no hit (they and the instance image disagree): the 3D box instead
        for k, o in enumerate(objs):
            if out[k] is None:
                out[k] = aabb_visibility(o.aabb, view.record, visible_px[k], opts.max_rays_per_object, opts.near)
        return out


def scene_has_labels(scene: Scene, views) -> bool:
    """True when the semantic detector can run: labelled objects, and every view (records) has an instance image."""
    return bool(any(o.role for o in scene.objects)) and all(v.instances for v in views)
